"""Model determination and pose in a known box (steps 2-4 of ``engine.pose.search``)."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.errors import NoVehicleFound
from engine.core.mesh import Template
from engine.templates.shape import base_key, height_variants

from .choice import joint_choice, projected_box
from .coarse import Candidate, template_candidates
from .confidence import fit_confidence
from .front_rear import decide, end_features, front_rear_view, lamp_ends
from .local_search import QUICK_ITER, QUICK_POINTS, refine_candidate
from .work_frame import WorkFrame, amodal_boxes, make_work_frame, open_reach, open_sides

REJECT_FRAC = 0.62  # robust distance above REJECT_FRAC * tau: nothing vehicle-like fits
# Quick searches only for coarse placements within COARSE_KEEP of the best coarse score over
# all templates, plus each template's best (so every template is ranked): fewer quick searches
# (at 1.2: 25 -> 10 an image on apollo-dev/pose). Measured with N_REFINE 2 and FLIP_KEEP for the other
# templates' quick results (engine.pose.choice): at 1.2 (the prototype's choice) apollo-dev/pose
# (40, boxes) kept 38/40 within 20 deg, but the synthetic recognition set lost its order
# (full method below average texture: a placement 1.2-1.35x behind did win after its quick
# search there); at 1.35 and 1.5 that order is back and apollo-dev/pose gives 37/40 within
# 20 deg, median 3.1 / 3.2 deg, elevation 3.5, class 16/40, whole fit 1.18 / 1.20 s median.
COARSE_KEEP = 1.35
# The best N_REFINE templates are refined fully (the paper refines two; with a third the
# results on 20 apollo-dev/pose images were identical, at ~100 ms more).
N_REFINE = 2
POLISH_ITER = 80  # the winner's last search (``polish``): steps, and points (all visible ones)
POLISH_POINTS = 100_000
# Adapted shape: the STRETCH_LEADING templates best after their quick search also try their
# stretched variants (engine.templates.shape.height_variants; a truck among them has none).
STRETCH_LEADING = 2
MAX_PLACEMENTS = 4  # coarse placements kept per template when a truncated box has several hypotheses
# A box at the bottom border keeps its stretched hypotheses only: placed by its other sides
# (engine.pose.coarse.anchored_layout) the 4 of our 100 synthetic bench_fit cases whose box
# touches the bottom (wheels on the border) went from 3 to 2 within 15 deg and from 4 to 2
# right templates (a truck turned round as a compact, one fitted as a pickup).
OPEN_BOTTOM = False


@dataclass(frozen=True)
class PoseSearchSettings:
    """The pose search's options (one value, passed through ``recover_pose``, the box-less and
    the in-box search alike). ``adapted_shape``: the ``STRETCH_LEADING`` leading templates also
    try their stretched heights (engine.templates.shape; off by default). ``n_refine_templates``
    (``N_REFINE``) templates are refined fully from their ``n_refine_each`` best quick results;
    ``flip_check``: the refined templates' flips are searched in the joint choice
    (engine.pose.choice). The defaults are the measured ones (constants above)."""

    adapted_shape: bool = False
    view: str | None = None  # the caller's prior on the end seen (engine.pose.view_prior); None: any
    n_refine_templates: int = N_REFINE
    n_refine_each: int = 1
    flip_check: bool = True
    turn_round: bool = True  # the front/rear decision (engine.pose.front_rear) may turn the winner round


DEFAULT_SEARCH = PoseSearchSettings()  # the measured defaults (a shared frozen value)


@dataclass
class PoseEstimate:
    """Result of ``recover_pose`` (distances in pixels of the caller's image).

    ``model_scores``: per template, the robust average closest-point distance of its best
    pose weighted by the shading factor of ``choice_cost`` (lower is better; the chosen
    model has the lowest; e.g. 2.0 px with factor 1.125 scores 2.25); ``chamfer_px``:
    Eq. 1.1 (plain model->image mean) at the final pose; ``chamfer_robust_px``: the robust
    one there; ``bbox`` [x, y, w, h] of the projected vehicle (render mesh, clipped to the
    image). ``model`` is the template's id whatever its adapted height (``template``).
    """

    model: str
    model_scores: dict[str, float]
    pose: Pose
    chamfer_px: float
    chamfer_robust_px: float
    bbox: list[float]
    timings_ms: dict[str, float]
    details: dict = field(default_factory=dict)
    template: Template | None = None  # the winner's template: stretched when its adapted shape won


def recover_in_box(
    img: np.ndarray, K: Intrinsics, box, templates: list[Template], settings: PoseSearchSettings = DEFAULT_SEARCH
) -> PoseEstimate:
    """Choose the template and recover its pose inside ``box`` [x, y, w, h] (caller px).

    ``img`` (H, W, C) float32, ``K`` sized to it, ``box`` and ``templates`` already checked
    by ``engine.pose.search.recover_pose``; ``settings`` the search's options. Raises
    NoVehicleFound when nothing fits.
    """
    t0 = time.perf_counter()
    # Coarse search of every template in the box.
    # A box at the image border: the vehicle may go on past it; its amodal hypotheses are
    # placed too, in one frame that reaches over them all (engine.pose.work_frame).
    H, W = img.shape[:2]
    hyps = amodal_boxes(box, W, H)
    # The box's closed sides place the views (and the frame reaches past the open ones) except
    # at the bottom border: OPEN_BOTTOM.
    opened = open_sides(box, W, H)
    sides = (*opened[:3], opened[3] and OPEN_BOTTOM)
    reach = _union(hyps + [open_reach(box, sides)]) if len(hyps) > 1 else None
    wf = make_work_frame(img, K, box, reach=reach)
    te = time.perf_counter()
    quick, coarse_s = _quick_searches(wf, hyps, templates, sides=sides)
    tc = te + coarse_s  # the coarse search's end (its quick searches follow it)
    tq = time.perf_counter()
    # Adapted shape: the leading templates' stretched variants (engine.templates.shape) join
    # from the same coarse-and-quick start; one that fits better wins on the same terms.
    if settings.adapted_shape:
        leading = _leaders(quick)[:STRETCH_LEADING]
        variants = [v for k in leading for v in height_variants(quick[k][0].template)]
        if variants:
            best = min(c.coarse for q in quick.values() for c in q)
            quick.update(_quick_searches(wf, hyps, variants, best=best, sides=sides)[0])
    t1 = time.perf_counter()
    # The paper's step: the best templates are refined fully (coarse-to-fine, visibility
    # re-rendered), from their best quick results.
    ranked = _leaders(quick)
    refined: list[Candidate] = []
    for k in ranked[: settings.n_refine_templates]:
        tried = [refine_candidate(c, wf, levels=(0, 1)) for c in quick[k][: settings.n_refine_each]]
        refined.append(min(tried + quick[k][:1], key=lambda c: c.score.robust))
    tr = time.perf_counter()
    win, choice_scores, win_cost, rival_cost, twin = joint_choice(
        img, K, wf, refined, quick, flips=settings.flip_check, view=settings.view
    )
    # Front or rear (engine.pose.front_rear): the winner against the best pose of its other
    # end, on their costs and the lamps; turned round when the twin is the likelier end.
    twin_cost = twin[1] if twin is not None else math.inf
    lamp = 0.0
    if twin is not None:
        lamp = lamp_ends(
            end_features(img, win.template, win.pose, K), end_features(img, twin[0].template, twin[0].pose, K)
        )
    p_end = decide(win_cost, twin_cost, lamp)
    turned = settings.turn_round and p_end < 0.5 and twin is not None
    if turned:
        rival_cost = min(rival_cost, win_cost)
        (win, win_cost), twin, twin_cost, p_end = twin, (win, win_cost), win_cost, 1.0 - p_end
    tp = time.perf_counter()
    win = polish(win, wf)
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
        details={
            "m2i_px": win.score.m2i / wf.scale,
            "i2m_px": win.score.i2m / wf.scale,
            "work_scale": wf.scale,
            "boxes_tried": [list(map(float, box))],
            "choice_cost": win_cost,
            "rival_cost": rival_cost,
            "confidence": fit_confidence(win_cost, rival_cost),
            "truncated": len(hyps) > 1,
            # The box's sides at the image border: not the vehicle's edges there.
            "open_sides": [n for n, o in zip(("left", "top", "right", "bottom"), opened) if o],
            "front_rear": {"view": front_rear_view(win.pose.azimuth_deg), "p": float(p_end)},
            "twin": None if twin is None else {"model": twin[0].template.id, "pose": twin[0].pose, "cost": twin_cost},
            "lamp": lamp,
            "turned_round": turned,
            "stage_ms": {
                "edges": (te - t0) * 1e3,
                "coarse": (tc - te) * 1e3,
                "quick": (tq - tc) * 1e3,
                "shape": (t1 - tq) * 1e3,
                "refine": (tr - t1) * 1e3,
                "choice": (tp - tr) * 1e3,
                "polish": (t2 - tp) * 1e3,
            },
        },
        template=win.template,
    )


def _leaders(quick: dict[str, list[Candidate]]) -> list[str]:
    """The keys of ``quick`` best first, one per template: a template's stretched variants
    (engine.templates.shape) are one template with its best height, so they do not take the
    refinement of the runner-up template (the paper refines the two best templates, not two
    heights of one)."""
    best: dict[str, str] = {}
    for k, q in quick.items():
        b = base_key(q[0].template)
        if b not in best or q[0].score.robust < quick[best[b]][0].score.robust:
            best[b] = k
    return sorted(best.values(), key=lambda k: quick[k][0].score.robust)


def _quick_searches(wf: WorkFrame, hyps, templates, best: float | None = None, sides=None) -> tuple[dict, float]:
    """Per template (keyed by its search mesh: a stretched variant is a template of its own
    here) its quick-searched coarse placements, best first: each template's best placement
    and those within COARSE_KEEP of the best coarse score over all (``best``, else over
    ``templates``) get a quick search (coarse level, library visibility). Returns that dict
    and the seconds the coarse search took."""
    t0 = time.perf_counter()
    coarse = {}
    for tpl in templates:
        cs = [c for b in hyps for c in template_candidates(tpl, wf, box=wf.to_work(b))]
        if sides is not None and any(sides):  # and each view placed by the box's closed sides alone
            cs += template_candidates(tpl, wf, sides=sides)
        # Over several hypotheses, a template's best few placements go on (each costs a quick search).
        coarse[tpl.search.key] = sorted(cs, key=lambda c: c.coarse)[: MAX_PLACEMENTS if len(hyps) > 1 else None]
    coarse_s = time.perf_counter() - t0
    if best is None:
        best = min((c.coarse for cs in coarse.values() for c in cs), default=np.inf)
    quick: dict[str, list[Candidate]] = {}
    for k, found in coarse.items():
        cs = [c for i, c in enumerate(found) if i == 0 or c.coarse <= COARSE_KEEP * best]
        tried = [
            refine_candidate(c, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0, rerender=False)
            for c in cs
        ]
        if tried:
            quick[k] = sorted(tried, key=lambda c: c.score.robust)
    return quick, coarse_s


def polish(win: Candidate, wf: WorkFrame) -> Candidate:
    """The chosen pose searched once more on the fine level with every visible edge point
    (the searches before use at most 300, ``engine.pose.scoring.MAX_REFINE_POINTS``) and up to
    POLISH_ITER steps; kept only where it lowers the robust distance. Why: a subset of 300
    points leaves the optimum a few degrees loose, and the loose part follows the box: on
    apollo-dev/pose (40 images x 5 jittered boxes, bench/bench_real_fit.py) the median
    per-image azimuth spread fell from 7.3 to 5.9 deg (within 20 deg 184/200 both), at
    about 30 ms a fit. Several starts (azimuth +-5, elevation +-3 deg) found lower distances
    but not better poses (16 images: azimuth error 3.9 -> 4.2 deg); not kept."""
    again = refine_candidate(win, wf, levels=(1,), max_iter=POLISH_ITER, n_points=POLISH_POINTS, jumps=0)
    return again if again.score.robust < win.score.robust else win


def _union(boxes) -> tuple[float, float, float, float]:
    x0 = min(b[0] for b in boxes)
    y0 = min(b[1] for b in boxes)
    x1 = max(b[0] + b[2] for b in boxes)
    y1 = max(b[1] + b[3] for b in boxes)
    return (x0, y0, x1 - x0, y1 - y0)
