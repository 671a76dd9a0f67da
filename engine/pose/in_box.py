"""Model determination and pose in a known box (steps 2-4 of ``engine.pose.search``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.errors import NoVehicleFound
from engine.core.mesh import Template

from .choice import joint_choice, projected_box
from .coarse import Candidate, template_candidates
from .local_search import QUICK_ITER, QUICK_POINTS, refine_candidate
from .work_frame import make_work_frame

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

def recover_in_box(img: np.ndarray, K: Intrinsics, box, templates: list[Template],
                   n_refine_templates: int = 3, n_refine_each: int = 1, flip_check: bool = True) -> PoseEstimate:
    """Choose the template and recover its pose inside ``box`` [x, y, w, h] (caller px).

    ``img`` (H, W, C) float32, ``K`` sized to it, ``box`` and ``templates`` already checked
    by ``engine.pose.search.recover_pose``. Raises NoVehicleFound when nothing fits.
    """
    t0 = time.perf_counter()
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
    win, choice_scores, win_cost = joint_choice(img, K, wf, refined, quick, flips=flip_check)
    t2 = time.perf_counter()
    tau = wf.fine[2]
    if win.score.robust > REJECT_FRAC * tau or win.score.n_model == 0:
        raise NoVehicleFound("no vehicle found in the image")
    bb = projected_box(win.template, win.pose, K)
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
