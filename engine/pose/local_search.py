"""The paper's local search: 27 translation + 27 rotation perturbations scored together, the
best accepted while it lowers the distance, else the step halved; a jump out of a local
minimum; coarse-to-fine over the work frame's pyramid.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.camera import Intrinsics, Pose

from .coarse import Candidate
from .model_edges import model_edges
from .scoring import MAX_REFINE_POINTS, PoseScorer, robust_score
from .work_frame import WorkFrame

QUICK_POINTS = 100  # points and iterations of the quick search after the coarse one
QUICK_ITER = 15


def _perturbations(
    pose: Pose, centre: np.ndarray, step_px: float, K: Intrinsics, radius_m: float
) -> tuple[np.ndarray, np.ndarray]:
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


def moved_far(a: Pose, b: Pose, rot_deg: float = 2.0, rel_t: float = 0.03) -> bool:
    """True when two poses differ enough for the set of visible edges to change."""
    c = float(np.clip((np.trace(a.R.T @ b.R) - 1) / 2, -1, 1))
    dt = np.linalg.norm(a.t - b.t) / max(np.linalg.norm(a.t), 1e-6)
    return math.degrees(math.acos(c)) > rot_deg or dt > rel_t


def _rodrigues_many(rvecs: np.ndarray) -> np.ndarray:
    """Vectorised ``engine.core.camera.rodrigues``: (N, 3) axis-angle -> (N, 3, 3)."""
    th = np.linalg.norm(rvecs, axis=1)
    k = rvecs / np.maximum(th, 1e-12)[:, None]
    Kx = np.zeros((len(rvecs), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2] = -k[:, 2], k[:, 1]
    Kx[:, 1, 0], Kx[:, 1, 2] = k[:, 2], -k[:, 0]
    Kx[:, 2, 0], Kx[:, 2, 1] = -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], np.cos(th)[:, None, None]
    return np.eye(3)[None] + s * Kx + (1 - c) * (Kx @ Kx)


def refine_pose(
    scorer: PoseScorer,
    pose: Pose,
    max_iter: int = 60,
    min_step: float = 0.3,
    max_step: float | None = None,
    jumps: int = 1,
    rerender: bool = True,
    visible: np.ndarray | None = None,
):
    """The paper's local search from ``pose`` on one pyramid level.

    Returns (pose, m2i, visible point indices of the last render, the pose rendered).

    Visibility is re-rendered only at accepted poses that moved far enough from the last
    render (``moved_far``; never with ``rerender`` False); the point orientations are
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
        if rerender and moved_far(p, vis_pose):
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


def refine_candidate(
    cand: Candidate,
    wf: WorkFrame,
    levels=(0, 1),
    max_iter: int = 40,
    n_points: int = MAX_REFINE_POINTS,
    jumps: int = 1,
    rerender: bool = True,
) -> Candidate:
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
        pose, _, vis, vis_pose = refine_pose(
            scorer, pose, max_iter=max_iter, jumps=jumps if lvl == levels[0] else 0, rerender=rerender, visible=vis
        )
    # The last render still holds for the final pose unless the search moved on since.
    reuse = vis if (rerender and not moved_far(pose, vis_pose)) else None
    return Candidate(
        cand.template, pose, robust_score(cand.template, pose, wf, reuse), cand.coarse, cand.view, cand.visible
    )
