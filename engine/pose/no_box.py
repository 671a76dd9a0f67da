"""Pose without a box: rough poses in the located boxes give tight boxes, then the box search."""

from __future__ import annotations

import time

from engine.core.errors import NoVehicleFound
from engine.templates.shape import height_variants

from .choice import projected_box
from .coarse import template_candidates
from .in_box import DEFAULT_SEARCH, PoseEstimate, PoseSearchSettings, recover_in_box
from .local_search import QUICK_ITER, QUICK_POINTS, refine_candidate
from .locate import box_iou, locate_vehicle
from .work_frame import make_work_frame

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
# Every distinct rough box (up to MAX_CANDIDATES) is reported in ``details["candidates"]``,
# best first: the winner, then the other vehicles (or clutter) the search saw - fitted fully
# when the search got to them, else with their rough template and azimuth - so that in a
# crowded scene the caller can pick another vehicle and fit it with its box.
MAX_CANDIDATES = 6
# A part of a vehicle is no vehicle: a fitted box that lies mostly (PART_INSIDE of its area)
# inside another fitted box of at least PART_AREA times its area, costing at most PART_COST
# times as much, is taken to be a part of that vehicle (a bumper and grille outline on
# apollo-dev q11 fitted as a small side view, 3.19 against the whole car's 3.22), and the
# larger one wins.
PART_INSIDE = 0.8
PART_AREA = 2.0
PART_COST = 1.1


def recover_without_box(img, K, templates, settings: PoseSearchSettings = DEFAULT_SEARCH) -> PoseEstimate:
    """No bbox: rough poses in the located boxes give tight boxes, then the bbox search.

    The located boxes (``engine.pose.locate``) are rough (median IoU with the true box 0.66 on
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
    t0 = time.perf_counter()
    located = locate_vehicle(img, templates, max_candidates=ROUGH_BOXES)
    if not located:
        raise NoVehicleFound("no vehicle found in the image")
    tried = []
    for loc in located:
        tried += rough_placements(make_work_frame(img, K, loc.bbox), templates, settings.adapted_shape)
    tried.sort(key=lambda c: c.score.robust)
    boxes: list[list[float]] = []
    rough: list = []  # the quick result each box came from
    for c in tried:
        b = projected_box(c.template, c.pose, K)
        if b[2] >= 8 and b[3] >= 8 and all(box_iou(b, o) < 0.5 for o in boxes):
            boxes.append(b)
            rough.append(c)
        if len(boxes) >= MAX_CANDIDATES:
            break
    if not boxes:
        raise NoVehicleFound("no vehicle found in the image")
    found: dict[int, dict] = {}  # per rough box: what the full search made of it
    results: list = []  # (estimate, choice_cost, rough box, its index) of every full search
    for i, b in enumerate(boxes[:BOX_FITS]):  # the rest are only reported (candidates)
        try:
            est = recover_in_box(img, K, tuple(float(v) for v in b), templates, settings)
        except NoVehicleFound:
            continue
        cost = est.details["choice_cost"]
        found[i] = {
            "bbox": [float(v) for v in est.bbox],
            "model": est.model,
            "azimuth_deg": float(est.pose.azimuth_deg),
            "cost": float(cost),
            "fitted": True,
            "confidence": float(est.details["confidence"]),
        }
        results.append((est, cost, b, i))
        if cost < CONFIDENT_COST:
            break
    if not results:
        raise NoVehicleFound("no vehicle found in the image")
    lowest = min(results, key=lambda r: r[1])
    best, _, best_box, win = _whole_vehicle(lowest, results) or lowest
    # Everything but the winner's own pose refinement counts as model selection.
    best.timings_ms["model_selection"] = (time.perf_counter() - t0) * 1000.0 - best.timings_ms["pose"]
    best.details["boxes_tried"] = [list(map(float, x.bbox)) for x in located] + [r[2] for r in results]
    best.details["rough_box"] = list(map(float, best_box))
    best.details["candidates"] = _candidates(boxes, rough, found, win)
    return best


def rough_placements(wf, templates, adapted_shape: bool = False) -> list:
    """The rough step in one work frame: a lighter coarse search of every template, then a
    quick search of the ``ROUGH_KEEP`` best placements (their refined candidates). With
    ``adapted_shape`` the coarse leader's stretched variants (engine.templates.shape) are placed too:
    a tall cabin over a car's body (cycles-dev g0, a toy sedan) is otherwise bounded at the
    body's top, and the box search that follows is squeezed into that box."""

    def coarse(tpls):
        return [
            c for tpl in tpls for c in template_candidates(tpl, wf, n_keep=ROUGH_VIEWS[0], n_fine_views=ROUGH_VIEWS[1])
        ]

    cands = sorted(coarse(templates), key=lambda c: c.coarse)
    if adapted_shape and cands:
        cands = sorted(cands + coarse(height_variants(cands[0].template)), key=lambda c: c.coarse)
    return [
        refine_candidate(c, wf, levels=(0,), max_iter=QUICK_ITER, n_points=QUICK_POINTS, jumps=0, rerender=False)
        for c in cands[:ROUGH_KEEP]
    ]


def template_box(img, K, box, template) -> tuple[float, float, float, float]:
    """The box ``template``'s own outline gives inside ``box``: the projected box of its best
    quick-searched placement there (the rough step of ``recover_without_box`` for one box and
    one template at its own height, ``rough_placements``). Why: the box search's prior wants the outline to
    fill the box, and a box
    cut to another template's outline (a pickup's bed, a compact's short nose) squeezes this one;
    ``box`` itself when nothing usable is found. ``img`` float (H, W, C), ``K`` sized to it."""
    quick = rough_placements(make_work_frame(img, K, box), [template])
    if not quick:
        return tuple(float(v) for v in box)
    best = min(quick, key=lambda c: c.score.robust)
    b = projected_box(best.template, best.pose, K)  # clipped to the image
    return tuple(float(v) for v in (b if b[2] >= 8 and b[3] >= 8 else box))


def _inside_fraction(a, b) -> float:
    """Share of box a's area [x, y, w, h] that lies inside box b."""
    ix = max(0.0, min(a[0] + a[2], b[0] + b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[1] + a[3], b[1] + b[3]) - max(a[1], b[1]))
    return ix * iy / max(a[2] * a[3], 1e-9)


def _whole_vehicle(lowest, results: list):
    """The fitted result (estimate, cost, box, index) whose vehicle ``lowest`` (the one of
    lowest cost) is a part of (see PART_INSIDE), or None. Worked number: a 175 x 54 px winner
    at cost 3.19 wholly inside a 334 x 343 px fit at 3.22 (12x its area, 1.01x its cost) gives
    way to it."""
    a = lowest[0].bbox
    wholes = [
        r
        for r in results
        if r is not lowest
        and r[0].bbox[2] * r[0].bbox[3] >= PART_AREA * a[2] * a[3]
        and r[1] <= PART_COST * lowest[1]
        and _inside_fraction(a, r[0].bbox) >= PART_INSIDE
    ]
    return min(wholes, key=lambda r: r[1]) if wholes else None


def _rough_entry(box, cand) -> dict:
    return {
        "bbox": [float(v) for v in box],
        "model": cand.template.id,
        "azimuth_deg": float(cand.pose.azimuth_deg),
        "cost": float(cand.score.robust * 2.0),
        "fitted": False,
        "confidence": None,
    }


def _candidates(boxes, rough, found: dict[int, dict], win: int) -> list[dict]:
    """The searched boxes as candidate vehicles: the winner (box ``win``: the lowest
    ``choice_cost`` unless it was a part of another, ``_whole_vehicle``) first, then the other
    fitted ones by cost, then those the search did not reach (a confident fit
    came first) by their rough robust distance x 2 (the worst shading factor: a rough
    placement is not judged by shading); one whose box repeats an earlier one's (IoU >= 0.5)
    is dropped."""
    out = [found[win]] + sorted((e for i, e in found.items() if i != win), key=lambda e: e["cost"])
    out += sorted(
        (_rough_entry(b, c) for i, (b, c) in enumerate(zip(boxes, rough)) if i not in found), key=lambda e: e["cost"]
    )
    kept: list[dict] = []
    for e in out:
        if all(box_iou(e["bbox"], k["bbox"]) < 0.5 for k in kept):
            kept.append(e)
    return kept
