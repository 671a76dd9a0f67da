"""The final choice of template and flip: refined results, their front/rear/mirror flips and
the other templates' best quick results ranked by edges x shading (``choice_cost``).
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.errors import NoVehicleFound
from engine.core.mesh import Template
from engine.templates.shape import height_scale_of

from .appearance import shading_factor
from .coarse import Candidate, angle_diff, flip_azimuths, placed_views_near
from .local_search import QUICK_ITER, QUICK_POINTS, refine_candidate
from .locate import box_iou
from .model_edges import model_edges, project_points
from .view_prior import pose_in_view
from .work_frame import WorkFrame

# Final choice (``joint_choice``): candidates ranked by ``choice_cost`` = robust distance x
# engine.pose.appearance.shading_factor.
FLIP_KEEP = 1.5  # flips (and other templates' quick results) this far behind on edges: not judged by shading
RIVAL_DEG = 20.0  # a candidate this far from the winner's azimuth is a rival answer, not the same one
# Priors a real camera gives (``prior_factor``). The caller's box is the vehicle's extent: a pose
# whose projected box, clipped to the image, overlaps it by less than BOX_IOU_OK is penalised
# by BOX_WEIGHT per unit of IoU missing (a cut-off rear view fitted as a small front view
# inside its box had IoU 0.47). At 0.8 it cost fits on apollo-dev/pose with jittered boxes
# (200: 178 within 20 deg against 185 without the prior; a template that is not the car's
# shape fills a box less well); at 0.6, 184. A camera below the ground plane (the vehicle's
# origin) is no road camera: x(1 + GROUND_WEIGHT per degree below 0).
BOX_IOU_OK = 0.6
BOX_WEIGHT = 2.0
GROUND_WEIGHT = 0.05
# The adapted shape's prior (engine.templates.shape): a template stretched by h costs
# x(1 + SHAPE_WEIGHT |ln h|), 1.018 at 1.2 and 1.034 at 1.4: a stretch must buy a little fit.
# Measured with boxes (apollo-dev/pose, cycles-dev within 20 deg of 40; KITTI of 3): at 0,
# 39 / 29 / 0; at 0.1, 39 / 28 / 0; at 0.25, 39 / 27 / 1, apollo-dev's elevation gain gone
# (3.6 -> 4.1 deg); unstretched templates only, 39 / 24 / 1. KITTI 000001's van turns to a
# front view as a 1.4x compact at 0.94x the cost of the sedan's true rear view.
SHAPE_WEIGHT = 0.1
# The front/rear twin (``turned_twin``, engine.pose.front_rear): a pose within TWIN_DEG of the
# winner's a + 180 or 180 - a is the other end's answer.
TWIN_DEG = 35.0
N_FINAL_REFINE = 2  # the best candidates on edges x shading refined before the priors judge


def flipped_candidates(cand: Candidate, wf: WorkFrame) -> list[Candidate]:
    """The candidate's front/rear and mirror alternatives, azimuths 180 - a, a + 180 and -a
    (elevation about the vehicle's centre kept), each placed into the box the candidate
    fills (``engine.pose.coarse.placed_views_near``); unscored."""
    me = model_edges(cand.template.search)
    c = me.centre
    C = cand.pose.camera_center - c
    az = math.degrees(math.atan2(C[1], C[0])) % 360.0
    el = math.degrees(math.atan2(C[2], math.hypot(C[0], C[1])))
    # Each flip is the best library view near its azimuth placed into the box the candidate
    # fills (coarse placement): turned about its centre, the same vehicle fills the box
    # differently (apollo-dev q20, a rear view from 27 deg: the turned compact was 20 % short
    # of its box, and a quick search does not make up such a scale).
    box = projected_box(cand.template, cand.pose, wf.K, clip_to=None)
    return placed_views_near(cand.template, wf, flip_azimuths(az), el, box)


def projected_box(tpl: Template, pose: Pose, K: Intrinsics, clip_to="image") -> list[float]:
    """[x, y, w, h] of the projected render mesh's vertices, clipped to the image of ``K``
    (``clip_to`` "image"), to a rect [x, y, w, h], or not at all (None)."""
    uv, z = project_points(tpl.render.vertices, pose.R, pose.t, K)
    uv = uv[z > 0]
    if len(uv) == 0:
        return [0.0, 0.0, 0.0, 0.0]
    lo, hi = uv.min(0), uv.max(0)
    if clip_to is not None:
        x, y, w, h = (-0.5, -0.5, float(K.width), float(K.height)) if clip_to == "image" else clip_to
        lo, hi = np.maximum(lo, [x, y]), np.minimum(hi, [x + w, y + h])
    return [float(lo[0]), float(lo[1]), float(max(hi[0] - lo[0], 0)), float(max(hi[1] - lo[1], 0))]


def joint_choice(
    img,
    K,
    wf: WorkFrame,
    refined: list[Candidate],
    quick: dict[str, list[Candidate]],
    flips: bool = True,
    view: str | None = None,
) -> tuple[Candidate, dict[str, float], float, float, tuple[Candidate, float] | None]:
    """Template and flip chosen together (step 4 of the module docstring).

    The candidates: each refined template's result, its three flips after the quick search
    of the coarse candidates (library visibility, no render; ``flips``), and every other
    template's best quick result (within FLIP_KEEP of the best, as the flips; with the
    adapted shape also the other heights of every template: ``quick`` is keyed by search
    mesh). Each costs ``choice_cost`` (robust distance x shading factor, work-frame px); the
    lowest wins, and a winner that was not fully refined is refined on the fine level (kept
    if that lowers its cost). Returns (winner, model_scores: per template its lowest cost in
    caller px - so the chosen model has the lowest score; a template not judged by shading scores its robust
    distance x 2, the worst factor, above any judged cost since it is 1.5x behind -, the
    winner's cost in work-frame px, the *rival's* cost: the lowest among the candidates whose
    azimuth is more than RIVAL_DEG from the winner's - a flip or another view -, inf when
    none was judged; ``engine.pose.confidence`` reads the ratio of the two) - and the
    *twin*, (candidate, cost) of the best pose of the winner's other end (``turned_twin``;
    None when none was searched), which ``engine.pose.front_rear`` weighs against it)."""
    cands = list(refined)
    done = {c.template.search.key for c in refined}  # ``quick`` is keyed by search mesh (stretched variants apart)
    cands += [q[0] for k, q in quick.items() if k not in done]
    if flips:
        tried = [
            refine_candidate(f, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0, rerender=False)
            for c in refined
            for f in flipped_candidates(c, wf)
        ]
        # A flip far behind on the edges cannot win on shading (it saves a render each).
        best = min(c.score.robust for c in cands + tried)
        cands += [f for f in tried if f.score.robust <= FLIP_KEEP * best]
    else:
        tried = []
    # A caller's view prior (engine.pose.view_prior): only poses of the end it names compete;
    # a refined front view of a rear-view image then loses to its flip.
    if view is not None:
        kept = [c for c in cands if pose_in_view(c.pose, view)]
        if not kept:
            raise NoVehicleFound(f"no pose seen from the vehicle's {view} fits the image")
        cands, refined = kept, [r for r in refined if any(r is c for c in kept)]
        tried = [f for f in tried if pose_in_view(f.pose, view)]
    # The same holds for the other templates' quick results (a render each).
    best = min(c.score.robust for c in cands)
    cands = [c for c in cands if any(c is r for r in refined) or c.score.robust <= FLIP_KEEP * best]
    # The camera priors judge a pose, not a rough placement: the two best candidates on edges x
    # shading alone are refined on the fine level first when they were not (a front/rear flip
    # placed from the library sits up to 20 % off its box until a fine search scales it).
    base = [choice_cost(img, K, c) for c in cands]
    fine = list(refined)
    for i in np.argsort(base)[:N_FINAL_REFINE]:
        c = cands[int(i)]
        if not any(c is r for r in refined):
            again = refine_candidate(c, wf, levels=(1,), jumps=0)
            cands.append(again)
            fine.append(again)
            base.append(choice_cost(img, K, again))
    costs = [b * prior_factor(c, wf) for b, c in zip(base, cands)]
    i = int(np.argmin(costs))
    win, win_cost = cands[i], costs[i]
    twin = turned_twin(img, K, wf, win, cands, costs, tried, fine)
    scores: dict[str, float] = {}  # per template id: a stretched variant counts as its template
    for c, v in zip(cands, costs):
        scores[c.template.id] = min(scores.get(c.template.id, math.inf), v / wf.scale)
    judged = set(scores)
    for q in quick.values():  # not judged by shading (FLIP_KEEP): the worst factor, 2
        k = q[0].template.id
        if k not in judged:
            scores[k] = min(scores.get(k, math.inf), 2.0 * q[0].score.robust / wf.scale)
    az = win.pose.azimuth_deg
    rival = min((v for c, v in zip(cands, costs) if angle_diff(c.pose.azimuth_deg, az) > RIVAL_DEG), default=math.inf)
    return win, scores, win_cost, float(rival), twin


def is_turned(a: float, b: float) -> bool:
    """Whether azimuth ``a`` is a turned-round twin of ``b``: within TWIN_DEG of b + 180 or
    of its mirror 180 - b, and more than RIVAL_DEG from b (a side view's mirror is itself).
    Worked numbers: 200 and 140 are twins of 20; 95 is no twin of 85."""
    near = min(angle_diff(a, b + 180.0), angle_diff(a, 180.0 - b))
    return near <= TWIN_DEG and angle_diff(a, b) > RIVAL_DEG


def turned_twin(img, K, wf: WorkFrame, win: Candidate, cands, costs, tried, fine) -> tuple[Candidate, float] | None:
    """The best candidate of the other end (``is_turned``) among the choice's candidates and
    the searched flips, refined on the fine level when it was not (as the winner was), with
    its choice cost x priors; None when no pose of the other end was searched."""
    a = win.pose.azimuth_deg
    seen = {id(c) for c in cands}
    every = list(zip(cands, costs)) + [(f, choice_cost(img, K, f, wf)) for f in tried if id(f) not in seen]
    pool = [(c, v) for c, v in every if is_turned(c.pose.azimuth_deg, a)]
    if not pool:
        return None
    twin, cost = min(pool, key=lambda cv: cv[1])
    if not any(twin is f for f in fine):
        again = refine_candidate(twin, wf, levels=(1,), jumps=0)
        c2 = choice_cost(img, K, again, wf)
        if c2 < cost:
            twin, cost = again, c2
    return twin, float(cost)


def prior_factor(cand: Candidate, wf: WorkFrame) -> float:
    """``(1 + BOX_WEIGHT * max(0, BOX_IOU_OK - IoU) + GROUND_WEIGHT * max(0, -elevation))
    * (1 + SHAPE_WEIGHT * |ln height_scale|)``: the IoU of the candidate's projected box
    (clipped to the image) with the frame's box, the template's adapted height. Worked number:
    IoU 0.4 at elevation -2 deg gives 1 + 2 * 0.2 + 0.05 * 2 = 1.5; stretched 1.2x, 1.53."""
    # Clipped to the part of the image the frame holds.
    ix, iy, iw, ih = wf.image_rect
    x0, y0 = max(ix, -0.5), max(iy, -0.5)
    seen = (x0, y0, min(ix + iw, wf.K.width - 0.5) - x0, min(iy + ih, wf.K.height - 0.5) - y0)
    iou = box_iou(projected_box(cand.template, cand.pose, wf.K, clip_to=seen), wf.box)
    shape = 1.0 + SHAPE_WEIGHT * abs(math.log(height_scale_of(cand.template)))
    return (1.0 + BOX_WEIGHT * max(0.0, BOX_IOU_OK - iou) + GROUND_WEIGHT * max(0.0, -cand.pose.elevation_deg)) * shape


def choice_cost(img: np.ndarray, K: Intrinsics, cand: Candidate, wf: WorkFrame | None = None) -> float:
    """The robust distance of a scored candidate (work-frame px) times its
    ``engine.pose.appearance.shading_factor`` (1 + 0.5 trimmed SH residual on the body +
    0.25 window/body grey ratio + 0.5 front-minus-rear lamp redness, in [0.85, 2.15]).
    Edges alone rank a box-like outline's flips
    and near-alike templates about equal; the shading does not. Worked number: robust
    3.0 px, residual 0.10, ratio 0.3 cost 3.0 * (1 + 0.05 + 0.075) = 3.38; its flip at
    2.9 px with residual 0.40 and ratio 1.0 costs 2.9 * (1 + 0.2 + 0.25) = 4.21 and loses
    despite the better edges. With the work frame ``wf`` the camera priors multiply in as
    well (``prior_factor``)."""
    prior = 1.0 if wf is None else prior_factor(cand, wf)
    return float(cand.score.robust * shading_factor(img, cand.template, cand.pose, K) * prior)
