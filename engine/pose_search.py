"""Model determination and 6-DOF pose recovery from one image (Hou et al., "Model
Determination" and "Pose Recovery", Eq. 1.1).

Pipeline of ``recover_pose``:

1. **Where**: the caller's ``bbox``. Without one (``_recover_without_box``): rough poses
   (coarse + quick search of all templates) in the best boxes of ``engine.locate`` give
   projected boxes, and the search below runs in up to four of them as if given (located
   boxes are rough; a fitted outline bounds the vehicle well); the fit of lowest
   ``choice_cost`` wins. Each box is cut out with a margin and resized so the vehicle is
   ``WORK_SIZE`` px across
   (the *work frame*: ``K`` cropped and scaled, so a pose means the same in both frames).
2. **Which model** (coarse search): every template's viewpoint library (azimuth every 10 deg
   over the full circle x elevations 0-40 deg, ``engine.pose_library``) is placed into the
   box over a few scales and shifts and scored with the truncated oriented model->image
   distance, all at once in numpy (layouts re-projected at the distance the box implies).
   Per template the two best distinct placements, plus the front/rear and mirror
   alternatives of the best (azimuth 180 - a, a + 180 and -a), become 3D poses.
3. **Pose** (local search, the paper's): every candidate gets a quick search on the coarse
   level first (ranking unrefined placements is unreliable); then from the best result of
   each of the three best templates (the paper refines two; one more costs little and
   catches close calls), 27 translation and 27 rotation perturbations (3 x 3 x 3 each) are scored together
   (vectorised projection + distance-transform lookup); the best is accepted when it lowers
   the distance, else the step is halved; the step starts from the current distance; when it
   stops above a threshold a large jump is tried to leave a local minimum. Coarse-to-fine
   over a 2-level pyramid; visibility (depth render) is refreshed only at accepted poses.
4. Template and flip are chosen together (``_joint_choice``): each refined template's three
   flips (azimuth 180 - a, a + 180, -a about the vehicle centre) are searched briefly; they,
   the refined results and the other templates' best quick results are ranked by
   ``choice_cost`` = robust distance x (1 + 0.5 shading residual + 0.25 window ratio)
   (``engine.pose_appearance``: one albedo x SH on the body, dark windows). Edges alone
   confuse a box-like outline with its flips and near-alike templates.

Distances are reported in pixels of the caller's image. Worked number: a work frame scaled
by 0.5 from the photo turns a 2.0 px work distance into 4.0 px.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from .camera import Intrinsics, Pose
from .chamfer import ChamferScore, draw_overlay, fast_oriented_lookup, image_to_model, model_to_image
from .edges import N_ORIENT, EdgeMap, edge_map, orientation_bin
from .errors import InputError, NoVehicleFound
from .mesh import Template
from .pose_appearance import shading_factor
from .pose_edges import ModelEdges, image_orientation, model_edges, project_points, visible_points
from .pose_library import ViewLibrary, aimed_pose, place_views, view_library

__all__ = ["PoseEstimate", "recover_pose", "draw_overlay", "refine_pose", "score_pose"]

WORK_SIZE = 150.0  # px: the vehicle box's larger side in the work frame
MARGIN = 0.3  # crop margin around the box, fraction of its larger side
TAU_FRAC = 0.06  # truncation distance as a fraction of the vehicle size (px / px)
MAX_REFINE_POINTS = 300
QUICK_POINTS = 100  # points and iterations of the quick search after the coarse one
QUICK_ITER = 15
# Final choice (``_joint_choice``): candidates ranked by ``choice_cost`` = robust distance x
# engine.pose_appearance.shading_factor.
FLIP_KEEP = 1.5  # flips whose robust distance exceeds 1.5x the best are not judged by shading
# Canny's high threshold in the work frame: the gradient exceeded by this fraction of its
# pixels (engine.edges.auto_canny; 0.11 elsewhere). A work frame is mostly vehicle, and at
# 0.11 the strong edges of saturated clutter beside it took the budget: a red or dark green
# body's window and panel lines fell below the threshold. Synthetic gallery set with boxes,
# 0.11 -> 0.22: right template 48 -> 51 of 54, azimuth within 15 deg 94 -> 100 %, full
# rank-1 0.895 -> 0.951; bench cases (250, two seeds) unchanged within noise (template
# 92.8 -> 93.6 %, azimuth within 15 deg 97.2 -> 96.8 %).
WORK_STRONG_FRACTION = 0.22
# A box enlarged more than UPSCALED times holds no finer detail than the photo: its weaker
# gradients are noise and compression blocks magnified, so it keeps the usual budget (on the
# KITTI cars, 30-43 px wide, 0.22 turned 2 of 3 azimuths within 20 deg into 1 of 3).
UPSCALED = 1.5
UPSCALED_STRONG_FRACTION = 0.11
REJECT_FRAC = 0.62  # robust distance above REJECT_FRAC * tau: nothing vehicle-like fits


@dataclass
class PoseEstimate:
    """Result of ``recover_pose`` (distances in pixels of the caller's image).

    ``model_scores``: per template, the robust average closest-point distance of its best
    pose weighted by the shading factor of ``choice_cost`` (lower is better; the chosen
    model has the lowest; e.g. 2.0 px with factor 1.125 scores 2.25); ``chamfer_px``:
    Eq. 1.1 (plain model->image mean) at the final pose; ``chamfer_robust_px``: the robust
    one there; ``bbox`` [x, y, w, h] of the projected vehicle (render mesh, clipped to the
    image).
    """

    model: str
    model_scores: dict[str, float]
    pose: Pose
    chamfer_px: float
    chamfer_robust_px: float
    bbox: list[float]
    timings_ms: dict[str, float]
    details: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- work frame


@dataclass
class WorkFrame:
    """The image around one box at work resolution, with its edge pyramid."""

    K: Intrinsics  # work-frame intrinsics (full level)
    scale: float  # work px per caller px
    box: tuple[float, float, float, float]  # the box in work px
    levels: list  # [(EdgeMap, Intrinsics, tau)] coarse -> fine

    @property
    def fine(self) -> tuple[EdgeMap, Intrinsics, float]:
        return self.levels[-1]


def make_work_frame(image: np.ndarray, K: Intrinsics, box, work_size: float = WORK_SIZE) -> WorkFrame:
    """Crop ``image`` around ``box`` [x, y, w, h] (caller px) with a margin, resize so the
    box's larger side is ``work_size`` px, and compute edges at two pyramid levels."""
    H, W = image.shape[:2]
    x, y, w, h = (float(v) for v in box)
    side = max(w, h, 4.0)
    m = MARGIN * side
    x0 = int(max(0, math.floor(x - m)))
    y0 = int(max(0, math.floor(y - m)))
    x1 = int(min(W, math.ceil(x + w + m)))
    y1 = int(min(H, math.ceil(y + h + m)))
    s = work_size / side
    crop = image[y0:y1, x0:x1]
    cw, ch = max(1, int(round((x1 - x0) * s))), max(1, int(round((y1 - y0) * s)))
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    work = cv2.resize(np.ascontiguousarray(crop), (cw, ch), interpolation=interp)
    if work.ndim == 2:
        work = work[:, :, None]
    Kc = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H).cropped(x0, y0, x1 - x0, y1 - y0)
    sx, sy = cw / (x1 - x0), ch / (y1 - y0)
    Kw = Intrinsics(Kc.fx * sx, Kc.fy * sy, (Kc.cx + 0.5) * sx - 0.5, (Kc.cy + 0.5) * sy - 0.5, cw, ch)
    boxw = ((x - x0 + 0.5) * sx - 0.5, (y - y0 + 0.5) * sy - 0.5, w * sx, h * sy)
    tau = TAU_FRAC * work_size
    levels = []
    half = cv2.resize(work, (max(1, cw // 2), max(1, ch // 2)), interpolation=cv2.INTER_AREA)
    Kh = Kw.scaled(0.5)
    Kh = Intrinsics(Kh.fx, Kh.fy, Kh.cx, Kh.cy, half.shape[1], half.shape[0])
    frac = WORK_STRONG_FRACTION if s <= UPSCALED else UPSCALED_STRONG_FRACTION
    levels.append((edge_map(half, truncate=tau / 2, blur_sigma=0.7, strong_fraction=frac), Kh, tau / 2))
    levels.append((edge_map(work, truncate=tau, strong_fraction=frac), Kw, tau))
    return WorkFrame(Kw, float(np.sqrt(sx * sy)), boxw, levels)


# ----------------------------------------------------------------------------- scoring


class PoseScorer:
    """Scores poses of one template against one edge map (one pyramid level)."""

    def __init__(self, me: ModelEdges, mesh, em: EdgeMap, K: Intrinsics, tau: float,
                 region=None, n_points: int = MAX_REFINE_POINTS) -> None:
        self.me, self.mesh, self.em, self.K, self.tau = me, mesh, em, K, tau
        self.n_points = n_points
        self.region = region  # i2m region in this level's px (None: the projected box)

    def visible(self, pose: Pose) -> np.ndarray:
        from .renderer import get_renderer

        # Visibility at reduced size: occlusion is a coarse property.
        Kv = self.K
        while max(Kv.width, Kv.height) > 160:
            Kv = Kv.scaled(0.5)
        g = get_renderer().render(self.mesh, pose, Kv)
        return visible_points(self.me, pose, Kv, g.depth)

    def subset(self, idx: np.ndarray, pose: Pose):
        """At most ``n_points`` of the visible points (evenly spread) and their orientation bins."""
        n = self.n_points
        if len(idx) > n:
            idx = idx[np.linspace(0, len(idx) - 1, n).round().astype(np.int64)]
        bins = orientation_bin(image_orientation(self.me, idx, pose, self.K), N_ORIENT)
        return idx, bins

    def m2i_many(self, R: np.ndarray, t: np.ndarray, idx: np.ndarray, bins: np.ndarray) -> np.ndarray:
        """Truncated oriented m2i of the points ``idx`` (bins fixed) under poses R (P,3,3), t (P,3)."""
        if len(idx) == 0:
            return np.full(len(R), self.tau)
        uv, z = project_points(self.me.points[idx], R, t, self.K)
        d = fast_oriented_lookup(self.em, uv, bins.astype(np.int32))
        d = np.where(z > 0, d, np.float32(self.tau))
        return d.mean(-1)

    def full(self, pose: Pose, idx: np.ndarray | None = None) -> ChamferScore:
        if idx is None:
            idx = self.visible(pose)
        if len(idx) == 0:
            H, W = self.em.shape
            return ChamferScore(float(np.hypot(H, W)), self.tau, self.tau, 0, 0)
        uv, _ = project_points(self.me.points[idx], pose.R, pose.t, self.K)
        bins = orientation_bin(image_orientation(self.me, idx, pose, self.K), N_ORIENT)
        plain = float(model_to_image(self.em, uv, None, None))
        m2i = float(model_to_image(self.em, uv, bins, self.tau))
        i2m, n = image_to_model(self.em, uv, self.tau, region=self.region)
        return ChamferScore(plain, m2i, i2m, int(len(idx)), n)


def score_pose(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics,
               tau_px: float | None = None) -> ChamferScore:
    """Plain (Eq. 1.1) and robust distances of ``template`` in ``pose`` over ``image`` at the
    image's own resolution (pixels). ``tau_px`` defaults to 6% of the projected box size."""
    H, W = image.shape[:2]
    Kimg = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    mesh = template.search
    me = model_edges(mesh)
    from .renderer import get_renderer

    g = get_renderer().render(mesh, pose, Kimg)
    idx = visible_points(me, pose, Kimg, g.depth)
    if tau_px is None:
        bb = g.bbox
        tau_px = TAU_FRAC * (max(bb[2], bb[3]) if bb else max(W, H))
    em = edge_map(image, truncate=tau_px)
    return PoseScorer(me, mesh, em, Kimg, tau_px).full(pose, idx)


# ----------------------------------------------------------------------------- coarse search


def _jitters(scales, shifts) -> np.ndarray:
    s, dx, dy = np.meshgrid(np.asarray(scales), np.asarray(shifts), np.asarray(shifts), indexing="ij")
    return np.stack([s.ravel(), dx.ravel(), dy.ravel()], axis=1).astype(np.float32)


JITTER_WIDE = _jitters((0.9, 1.0, 1.1), (-0.06, 0.0, 0.06))
JITTER_FINE = _jitters((0.88, 0.94, 1.0, 1.06, 1.12), (-0.08, -0.04, 0.0, 0.04, 0.08))


def coarse_scores(lib: ViewLibrary, em: EdgeMap, box, jit: np.ndarray, views=None,
                  stride: int = 1, layout: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Truncated oriented m2i of (view, jitter) placements of the library in ``box``.

    Placement: ``uv = centre + size * (shift + scale * norm_uv)``, size = sqrt(w h) of the
    box, (shift, scale) the rows of ``jit``; ``views`` selects views (default all), ``stride``
    thins their points; ``layout`` (V, P, 2) replaces the library's reference layouts. Returns (scores (V, J), placements (V, J, 3) = (u, v, size)).
    """
    x, y, w, h = box
    size = math.sqrt(max(w * h, 1.0))
    c = np.array([x + w / 2 - 0.5, y + h / 2 - 0.5], np.float32)
    vsel = np.arange(lib.n_views) if views is None else np.asarray(views)
    nuv = (lib.norm_uv if layout is None else layout)[vsel, ::stride]
    bins = lib.bins[vsel, ::stride].astype(np.int32)
    wts = lib.weight[vsel, ::stride]
    sz = (size * jit[:, 0]).astype(np.float32)  # (J,)
    cen = (c[None, :] + size * jit[:, 1:]).astype(np.float32)  # (J, 2)
    uv = cen[None, :, None, :] + sz[None, :, None, None] * nuv[:, None, :, :]  # (V,J,P,2)
    d = fast_oriented_lookup(em, uv, bins[:, None, :])
    sc = np.einsum("vjp,vp->vj", d, wts) / np.maximum(wts.sum(-1), 1.0)[:, None]
    place = np.concatenate([np.broadcast_to(cen[None], sc.shape + (2,)),
                            np.broadcast_to(sz[None, :, None], sc.shape + (1,))], axis=-1)
    return sc, place


@dataclass
class Candidate:
    template: Template
    pose: Pose
    score: ChamferScore | None  # robust score at the fine level (None: not scored yet)
    coarse: float  # coarse-search m2i
    view: int = -1
    visible: np.ndarray | None = None  # the library view's visible point subset


def _flip_azimuths(a: float) -> list[float]:
    """Front/rear and mirror alternatives of azimuth ``a``: 180 - a, a + 180, -a (mod 360)."""
    return [(180.0 - a) % 360.0, (a + 180.0) % 360.0, (-a) % 360.0]


def template_candidates(tpl: Template, wf: WorkFrame, n_keep: int = 3, n_fine_views: int = 14) -> list[Candidate]:
    """Coarse search of one template in a work frame: its ``n_keep`` best distinct
    placements and the flips of the best, as 3D poses (unscored: ``score`` None).

    Two stages: every view at a few placements on the coarse pyramid level, then the best
    ``n_fine_views`` views (plus the front/rear/mirror alternatives of the best) over a finer
    placement grid on the fine level."""
    lib = view_library(tpl.search)
    emc, _, _ = wf.levels[0]
    em, K, tau = wf.fine
    placed = place_views(lib, K, wf.box)
    box_c = tuple(b * 0.5 for b in wf.box)
    sc0, _ = coarse_scores(lib, emc, box_c, JITTER_WIDE, stride=3, layout=placed.norm_uv)
    view0 = sc0.min(1)
    order = np.argsort(view0)
    views = list(order[:n_fine_views])
    a0, e0 = lib.azimuth[order[0]], lib.elevation[order[0]]
    for fa in _flip_azimuths(a0):
        near = np.flatnonzero((_ang_diff_arr(lib.azimuth, fa) <= 15) & (np.abs(lib.elevation - e0) <= 10))
        views.extend(int(v) for v in near)
    views = np.unique(np.asarray(views, np.int64))
    sc, place = coarse_scores(lib, em, wf.box, JITTER_FINE, views=views, layout=placed.norm_uv)
    best_j = sc.argmin(1)
    view_sc = sc[np.arange(len(views)), best_j]
    order = np.argsort(view_sc)
    picks: list[int] = []
    for i in order:
        a, e = lib.azimuth[views[i]], lib.elevation[views[i]]
        if all(_ang_diff(a, lib.azimuth[views[p]]) > 20 or abs(e - lib.elevation[views[p]]) > 6 for p in picks):
            picks.append(int(i))
        if len(picks) >= n_keep:
            break
    # The front/rear and mirror alternatives of the best view: the best view near each.
    a0, e0 = lib.azimuth[views[picks[0]]], lib.elevation[views[picks[0]]]
    for fa in _flip_azimuths(a0):
        near = np.flatnonzero((_ang_diff_arr(lib.azimuth[views], fa) <= 15)
                              & (np.abs(lib.elevation[views] - e0) <= 10))
        if len(near):
            i = int(near[np.argmin(view_sc[near])])
            if i not in picks:
                picks.append(i)
    out = []
    for i in picks:
        cu, cv, sz = place[i, best_j[i]]
        v = int(views[i])
        out.append(Candidate(tpl, placed.pose_for_box(lib, v, (cu, cv), sz, K), None, float(view_sc[i]), v,
                             lib.point_idx[v][lib.weight[v] > 0]))
    return out


def _grow(box, frac):
    x, y, w, h = box
    return (x - frac * w, y - frac * h, w * (1 + 2 * frac), h * (1 + 2 * frac))


def _ang_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def _ang_diff_arr(a: np.ndarray, b: float) -> np.ndarray:
    return np.abs((a - b + 180.0) % 360.0 - 180.0)


# ----------------------------------------------------------------------------- local search


def _perturbations(pose: Pose, centre: np.ndarray, step_px: float, K: Intrinsics,
                   radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The paper's 27 translation + 27 rotation perturbations of ``pose`` (3 x 3 x 3 each).

    Steps are in pixels of motion: lateral translation ``step * z / f``, depth translation
    ``step / r_px * z`` (r_px = projected vehicle radius), rotation ``step / r_px`` rad about
    the camera axes through the vehicle centre. Returns R (54, 3, 3), t (54, 3).
    """
    c = pose.R @ centre + pose.t  # vehicle centre in the camera frame
    z = max(float(c[2]), 1e-3)
    f = math.sqrt(K.fx * K.fy)
    r_px = max(f * radius_m / z, 1.0)
    g = np.array([-1.0, 0.0, 1.0])
    d = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # (27, 3)
    dt = d * np.array([step_px * z / f, step_px * z / f, step_px / r_px * z])
    Rt = np.broadcast_to(pose.R, (27, 3, 3))
    tt = pose.t[None, :] + dt
    ang = d * (step_px / r_px)
    Rr = _rodrigues_many(ang)
    R2 = Rr @ pose.R
    t2 = np.einsum("nij,j->ni", Rr, pose.t - c) + c
    return np.concatenate([Rt, R2]), np.concatenate([tt, t2])


def _moved(a: Pose, b: Pose, rot_deg: float = 2.0, rel_t: float = 0.03) -> bool:
    """True when two poses differ enough for the set of visible edges to change."""
    c = float(np.clip((np.trace(a.R.T @ b.R) - 1) / 2, -1, 1))
    dt = np.linalg.norm(a.t - b.t) / max(np.linalg.norm(a.t), 1e-6)
    return math.degrees(math.acos(c)) > rot_deg or dt > rel_t


def _rodrigues_many(rvecs: np.ndarray) -> np.ndarray:
    """Vectorised ``engine.camera.rodrigues``: (N, 3) axis-angle -> (N, 3, 3)."""
    th = np.linalg.norm(rvecs, axis=1)
    k = rvecs / np.maximum(th, 1e-12)[:, None]
    Kx = np.zeros((len(rvecs), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2] = -k[:, 2], k[:, 1]
    Kx[:, 1, 0], Kx[:, 1, 2] = k[:, 2], -k[:, 0]
    Kx[:, 2, 0], Kx[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3)[None] + s * Kx + (1 - c) * (Kx @ Kx)


def refine_pose(scorer: PoseScorer, pose: Pose, max_iter: int = 60, min_step: float = 0.3,
                max_step: float | None = None, jumps: int = 1, rerender: bool = True,
                visible: np.ndarray | None = None):
    """The paper's local search from ``pose`` on one pyramid level.

    Returns (pose, m2i, visible point indices of the last render, the pose rendered).

    Visibility is re-rendered only at accepted poses that moved far enough from the last
    render (``_moved``; never with ``rerender`` False); the point orientations are
    refreshed at every accepted pose. ``visible`` gives the start's visible points (no
    first render)."""
    me = scorer.me
    centre = me.centre
    radius = 0.5 * float(np.linalg.norm(me.extent[:2]))
    tau = scorer.tau
    max_step = max_step if max_step is not None else 0.5 * tau
    vis_pose = pose
    vis = scorer.visible(pose) if visible is None else visible
    idx, bins = scorer.subset(vis, pose)
    cur = float(scorer.m2i_many(pose.R[None], pose.t[None], idx, bins)[0])
    # The step follows the current distance: far from a fit, move far.
    step = float(np.clip(0.6 * cur, min_step * 2, max_step))
    best_pose, best = pose, cur
    jumps_left = jumps

    def accept(p: Pose):
        nonlocal vis_pose, vis, idx, bins
        if rerender and _moved(p, vis_pose):
            vis_pose, vis = p, scorer.visible(p)
        idx, bins = scorer.subset(vis, p)
        return float(scorer.m2i_many(p.R[None], p.t[None], idx, bins)[0])

    for _ in range(max_iter):
        R, t = _perturbations(pose, centre, step, scorer.K, radius)
        sc = scorer.m2i_many(R, t, idx, bins)
        k = int(np.argmin(sc))
        if sc[k] < cur - 1e-4:
            pose = Pose(R[k], t[k])
            cur = accept(pose)
            if cur < best:
                best_pose, best = pose, cur
            continue
        step *= 0.5
        if step >= min_step:
            continue
        # Stuck. Well fitted: stop. Otherwise jump far (the best of the 54 perturbations at a
        # large step, even if worse) and search again from there.
        if jumps_left <= 0 or best < 0.25 * tau:
            break
        jumps_left -= 1
        R, t = _perturbations(best_pose, centre, 4.0 * max_step, scorer.K, radius)
        sc = scorer.m2i_many(R, t, idx, bins)
        sc[13] = np.inf  # the identity (no translation) is not a jump
        sc[27 + 13] = np.inf
        k = int(np.argmin(sc))
        pose = Pose(R[k], t[k])
        cur = accept(pose)
        step = max_step
    return best_pose, best, vis, vis_pose


def refine_candidate(cand: Candidate, wf: WorkFrame, levels=(0, 1), max_iter: int = 40,
                     n_points: int = MAX_REFINE_POINTS, jumps: int = 1, rerender: bool = True) -> Candidate:
    """Local search of one candidate over the given pyramid levels (coarse to fine; a jump
    is allowed on the coarsest one only); the result is scored robustly at the fine level.

    With ``rerender`` False (the quick search) the search renders nothing: its visible
    points are the candidate's library view's (``Candidate.visible``); the score renders
    once (image->model needs every visible edge, not a subset)."""
    pose = cand.pose
    mesh = cand.template.search
    me = model_edges(mesh)
    vis = cand.visible if not rerender else None
    vis_pose = pose
    for lvl in levels:
        em, K, tau = wf.levels[lvl]
        scorer = PoseScorer(me, mesh, em, K, tau, n_points=n_points)
        pose, _, vis, vis_pose = refine_pose(scorer, pose, max_iter=max_iter,
                                             jumps=jumps if lvl == levels[0] else 0, rerender=rerender,
                                             visible=vis)
    # The last render still holds for the final pose unless the search moved on since.
    reuse = vis if (rerender and not _moved(pose, vis_pose)) else None
    return Candidate(cand.template, pose, robust_score(cand.template, pose, wf, reuse), cand.coarse, cand.view,
                     cand.visible)


def robust_score(tpl: Template, pose: Pose, wf: WorkFrame, visible: np.ndarray | None = None) -> ChamferScore:
    """Plain and robust distances of ``tpl`` in ``pose`` at the work frame's fine level (the
    image->model part over the caller's box grown by 5 %); ``visible`` reuses a visibility."""
    em, K, tau = wf.fine
    mesh = tpl.search
    return PoseScorer(model_edges(mesh), mesh, em, K, tau, region=_grow(wf.box, 0.05)).full(pose, visible)


# ----------------------------------------------------------------------------- entry point


def _check_inputs(image: np.ndarray, bbox):
    img = np.asarray(image)
    if img.ndim not in (2, 3) or img.size == 0:
        raise InputError("the image must be an (H, W) or (H, W, C) array")
    H, W = img.shape[:2]
    if min(H, W) < 32:
        raise InputError(f"the image is {W}x{H} pixels; pose recovery needs at least 32 pixels on each side")
    if bbox is None:
        return None
    try:
        x, y, w, h = (float(v) for v in bbox)
    except (TypeError, ValueError):
        raise InputError("bbox must be four numbers x,y,w,h") from None
    if not all(math.isfinite(v) for v in (x, y, w, h)) or w <= 0 or h <= 0:
        raise InputError("bbox must have a positive width and height")
    if x < -0.5 or y < -0.5 or x + w > W + 0.5 or y + h > H + 0.5:
        raise InputError(f"bbox {x:g},{y:g},{w:g},{h:g} lies outside the {W}x{H} image")
    if w < 8 or h < 8:
        raise InputError("bbox is smaller than 8 pixels; the vehicle is too small to fit")
    return (x, y, w, h)


def recover_pose(image: np.ndarray, K: Intrinsics, bbox=None, templates=None,
                 spectrum: str = "visible", n_refine_templates: int = 3, n_refine_each: int = 1,
                 flip_check: bool = True) -> PoseEstimate:
    """Choose the template and recover its pose from one image (see module docstring).

    ``image``: engine float image (H, W, C) in [0, 1]; ``K``: the camera (its width/height
    are taken from the image); ``bbox`` [x, y, w, h] of the vehicle when known; ``templates``
    a list of ``engine.mesh.Template`` (default: all of ``engine.templates``). ``spectrum``
    only selects how the image is turned to grey (edges do not depend on colour).
    Raises InputError for a bad image/bbox and NoVehicleFound when nothing fits.
    """
    box = _check_inputs(image, bbox)
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    H, W = img.shape[:2]
    K = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    if templates is None:
        from .templates import list_templates

        templates = list_templates()
    templates = list(templates)
    if not templates:
        raise InputError("no templates to fit")
    t0 = time.perf_counter()
    if box is None:
        return _recover_without_box(img, K, templates, n_refine_templates, n_refine_each, flip_check, t0)
    # Coarse search of every template in the box.
    wf = make_work_frame(img, K, box)
    coarse = {tpl.id: template_candidates(tpl, wf) for tpl in templates}
    # A quick local search (coarse level, library visibility) of every placement: unrefined
    # placements are too rough to compare templates by.
    quick: dict[str, list[Candidate]] = {}
    for tpl in templates:
        tried = [refine_candidate(c, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS,
                                  jumps=0, rerender=False) for c in coarse[tpl.id]]
        quick[tpl.id] = sorted(tried, key=lambda c: c.score.robust)
    t1 = time.perf_counter()
    # The paper's step: the best templates are refined fully (coarse-to-fine, visibility
    # re-rendered), from their best quick results.
    ranked = sorted(quick, key=lambda k: quick[k][0].score.robust)
    refined: list[Candidate] = []
    for k in ranked[:n_refine_templates]:
        tried = [refine_candidate(c, wf, levels=(0, 1)) for c in quick[k][:n_refine_each]]
        refined.append(min(tried + quick[k][:1], key=lambda c: c.score.robust))
    win, choice_scores, win_cost = _joint_choice(img, K, wf, refined, quick, flips=flip_check)
    t2 = time.perf_counter()
    tau = wf.fine[2]
    if win.score.robust > REJECT_FRAC * tau or win.score.n_model == 0:
        raise NoVehicleFound("no vehicle found in the image")
    bb = _projected_box(win.template, win.pose, K)
    return PoseEstimate(
        model=win.template.id,
        model_scores={k: float(v) for k, v in choice_scores.items()},
        pose=win.pose,
        chamfer_px=float(win.score.plain / wf.scale),
        chamfer_robust_px=float(win.score.robust / wf.scale),
        bbox=bb,
        timings_ms={"model_selection": (t1 - t0) * 1000.0, "pose": (t2 - t1) * 1000.0},
        details={"m2i_px": win.score.m2i / wf.scale, "i2m_px": win.score.i2m / wf.scale,
                 "work_scale": wf.scale, "boxes_tried": [list(map(float, box))], "choice_cost": win_cost},
    )


ROUGH_KEEP = 5  # no bbox: quick searches per located box (over all templates) for the rough pose
ROUGH_BOXES = 6  # located boxes tried
ROUGH_VIEWS = (2, 6)  # ... from a lighter coarse search: placements kept, views on the fine level
# At most BOX_FITS distinct rough boxes are searched fully, stopping at the first fit whose
# ``choice_cost`` (work-frame px, so relative to the box) is below CONFIDENT_COST. Synthetic
# gallery set: right fits (template right, azimuth within 15 deg, IoU >= 0.6) cost 1.6 / 2.3 /
# 3.5 (10th / 50th / 90th percentile), fits on clutter or wrong ones 3.7 or more (5th
# percentile), none below 2.8; without boxes, full rank-1 74.3 % with three boxes, 77.4 % with
# four (a confident fit stops early, so the median time barely moves).
BOX_FITS = 4
CONFIDENT_COST = 2.8


def _recover_without_box(img, K, templates, n_refine_templates, n_refine_each, flip_check, t0) -> PoseEstimate:
    """No bbox: rough poses in the located boxes give tight boxes, then the bbox search.

    The located boxes (``engine.locate``) are rough (median IoU with the true box 0.66 on
    the synthetic gallery set; clutter fools the chamfer locator), and both the coarse
    placement and the image->model term depend on the box. So: in each of the
    ``ROUGH_BOXES`` best located boxes a lighter coarse search of every template and a quick
    search of its ``ROUGH_KEEP`` best placements; the projected boxes of the best of those
    (work-frame distances are relative to the box size, so boxes compare by them) - even a
    wrong template's outline, aligned to the edges, bounds the vehicle closely - are handed
    to the bbox path, best first, up to ``BOX_FITS`` distinct ones, stopping at a confident
    fit; the fit of lowest ``choice_cost`` wins (edges alone rank clutter as high as the
    vehicle; shading and dark windows do not). On the synthetic gallery set this took
    template-and-azimuth-right fits from 35 to 41 of 54 images with three boxes (median 1.4 -> 2.4 s)."""
    from .locate import _iou, locate_vehicle

    located = locate_vehicle(img, templates, max_candidates=ROUGH_BOXES)
    if not located:
        raise NoVehicleFound("no vehicle found in the image")
    tried = []
    for loc in located:
        wf = make_work_frame(img, K, loc.bbox)
        cands = sorted((c for tpl in templates for c in template_candidates(tpl, wf, n_keep=ROUGH_VIEWS[0],
                                                                             n_fine_views=ROUGH_VIEWS[1])),
                       key=lambda c: c.coarse)
        tried += [refine_candidate(c, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0,
                                   rerender=False) for c in cands[:ROUGH_KEEP]]
    tried.sort(key=lambda c: c.score.robust)
    boxes: list[list[float]] = []
    for c in tried:
        b = _projected_box(c.template, c.pose, K)
        if b[2] >= 8 and b[3] >= 8 and all(_iou(b, o) < 0.5 for o in boxes):
            boxes.append(b)
        if len(boxes) >= BOX_FITS:
            break
    if not boxes:
        raise NoVehicleFound("no vehicle found in the image")
    best, best_cost, best_box, fitted = None, math.inf, None, []
    for b in boxes:
        try:
            est = recover_pose(img, K, bbox=b, templates=templates, n_refine_templates=n_refine_templates,
                               n_refine_each=n_refine_each, flip_check=flip_check)
        except NoVehicleFound:
            continue
        fitted.append(b)
        cost = est.details["choice_cost"]
        if cost < best_cost:
            best, best_cost, best_box = est, cost, b
        if cost < CONFIDENT_COST:
            break
    if best is None:
        raise NoVehicleFound("no vehicle found in the image")
    # Everything but the winner's own pose refinement counts as model selection.
    best.timings_ms["model_selection"] = (time.perf_counter() - t0) * 1000.0 - best.timings_ms["pose"]
    best.details["boxes_tried"] = [list(map(float, x.bbox)) for x in located] + fitted
    best.details["rough_box"] = list(map(float, best_box))
    return best


def _flipped(cand: Candidate, wf: WorkFrame) -> list[Candidate]:
    """The candidate's pose turned to azimuths 180 - a, a + 180 and -a about the vehicle's
    centre: same camera distance and elevation, the centre kept on the same pixel."""
    me = model_edges(cand.template.search)
    c = me.centre
    C = cand.pose.camera_center - c
    az = math.degrees(math.atan2(C[1], C[0])) % 360.0
    el = math.degrees(math.atan2(C[2], math.hypot(C[0], C[1])))
    d = float(np.linalg.norm(C))
    uv, _ = project_points(c[None], cand.pose.R, cand.pose.t, wf.K)
    lib = view_library(cand.template.search)
    out = []
    for fa in _flip_azimuths(az):
        # The nearest library view's visible points stand in for a render (a quick search).
        v = int(np.argmin(_ang_diff_arr(lib.azimuth, fa) + np.abs(lib.elevation - el)))
        out.append(Candidate(cand.template, aimed_pose(fa, el, d, c, wf.K, uv[0]), None, cand.coarse, v,
                             lib.point_idx[v][lib.weight[v] > 0]))
    return out


def _projected_box(tpl: Template, pose: Pose, K: Intrinsics) -> list[float]:
    """[x, y, w, h] of the projected render mesh's vertices, clipped to the image."""
    uv, z = project_points(tpl.render.vertices, pose.R, pose.t, K)
    uv = uv[z > 0]
    if len(uv) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    lo = np.maximum(uv.min(0), -0.5)
    hi = np.minimum(uv.max(0), [K.width - 0.5, K.height - 0.5])
    return [float(lo[0]), float(lo[1]), float(max(hi[0] - lo[0], 0)), float(max(hi[1] - lo[1], 0))]



def _joint_choice(img, K, wf: WorkFrame, refined: list[Candidate], quick: dict[str, list[Candidate]],
                  flips: bool = True) -> tuple[Candidate, dict[str, float], float]:
    """Template and flip chosen together (step 4 of the module docstring).

    The candidates: each refined template's result, its three flips after the quick search
    of the coarse candidates (library visibility, no render; ``flips``), and every other
    template's best quick result. Each costs
    ``choice_cost`` (robust distance x shading factor, work-frame px); the lowest wins, and a
    winner that was not fully refined is refined on the fine level (kept if that lowers its
    cost). Returns (winner, model_scores: per template its lowest cost in caller px - so the
    chosen model has the lowest score -, the winner's cost in work-frame px)."""
    cands = list(refined)
    done = {c.template.id for c in refined}
    cands += [q[0] for k, q in quick.items() if k not in done]
    if flips:
        tried = [refine_candidate(f, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0,
                                  rerender=False) for c in refined for f in _flipped(c, wf)]
        # A flip far behind on the edges cannot win on shading (it saves a render each).
        best = min(c.score.robust for c in cands + tried)
        cands += [f for f in tried if f.score.robust <= FLIP_KEEP * best]
    costs = [choice_cost(img, K, c) for c in cands]
    i = int(np.argmin(costs))
    win, win_cost = cands[i], costs[i]
    if not any(win is r for r in refined):
        again = refine_candidate(win, wf, levels=(1,), jumps=0)
        again_cost = choice_cost(img, K, again)
        if again_cost < win_cost:
            win, win_cost = again, again_cost
            cands.append(again)
            costs.append(again_cost)
    scores: dict[str, float] = {}
    for c, v in zip(cands, costs):
        scores[c.template.id] = min(scores.get(c.template.id, math.inf), v / wf.scale)
    return win, scores, win_cost


def choice_cost(img: np.ndarray, K: Intrinsics, cand: Candidate) -> float:
    """The robust distance of a scored candidate (work-frame px) times its
    ``engine.pose_appearance.shading_factor`` (1 + 0.5 trimmed SH residual on the body +
    0.25 window/body grey ratio, in [1, 2]). Edges alone rank a box-like outline's flips
    and near-alike templates about equal; the shading does not. Worked number: robust
    3.0 px, residual 0.10, ratio 0.3 cost 3.0 * (1 + 0.05 + 0.075) = 3.38; its flip at
    2.9 px with residual 0.40 and ratio 1.0 costs 2.9 * (1 + 0.2 + 0.25) = 4.21 and loses
    despite the better edges."""
    return float(cand.score.robust * shading_factor(img, cand.template, cand.pose, K))
