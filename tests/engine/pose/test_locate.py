"""Finding the vehicle without a bbox (chamfer search over positions, scales and views)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.pose.locate import box_iou, locate_vehicle
from engine.pose.search import recover_pose
from engine.sim.pose_cases import angle_error_deg, random_case
from engine.templates.registry import list_templates


@pytest.fixture(scope="module")
def templates():
    return list_templates()


def test_iou():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == pytest.approx(1.0)
    assert box_iou((0, 0, 10, 10), (5, 0, 10, 10)) == pytest.approx(50 / 150)
    assert box_iou((0, 0, 10, 10), (20, 20, 5, 5)) == 0.0


def test_boxes_are_inside_the_image_and_ranked(templates):
    c = random_case(np.random.default_rng(5), templates, 320, 240)
    found = locate_vehicle(c.image, templates, max_candidates=3)
    assert 1 <= len(found) <= 3
    assert [f.score for f in found] == sorted(f.score for f in found)
    for f in found:
        x, y, w, h = f.bbox
        assert x >= 0 and y >= 0 and x + w <= 320 + 1e-6 and y + h <= 240 + 1e-6 and w > 0 and h > 0
        assert f.template in {t.id for t in templates}


@pytest.mark.slow
def test_finds_the_vehicle_on_cluttered_backgrounds(templates):
    """12 cluttered, noisy renders: one of the three boxes overlaps the vehicle (IoU > 0.5)
    in most of them; the best box in at least half (measured: 90 % and 65 % on 20)."""
    rng = np.random.default_rng(11)
    any_hit, top_hit = [], []
    for _ in range(12):
        c = random_case(rng, templates, 320, 240)
        ious = [box_iou(f.bbox, c.bbox) for f in locate_vehicle(c.image, templates, max_candidates=3)]
        any_hit.append(max(ious) > 0.5)
        top_hit.append(ious[0] > 0.5)
    assert np.mean(any_hit) >= 0.75
    assert np.mean(top_hit) >= 0.5


@pytest.mark.slow
def test_recover_pose_without_bbox_on_plain_backgrounds(templates):
    """No bbox, gradient backgrounds: the fitted vehicle's box and azimuth are right in most
    cases (measured: 3 of these 4, the fourth has the right azimuth and IoU 0.53)."""
    hits = 0
    for seed in (8, 9, 10, 12):
        c = random_case(np.random.default_rng(seed), templates, 320, 240, background="gradient")
        est = recover_pose(c.image, c.K, templates=templates)
        assert len(est.details["boxes_tried"]) >= 1
        hits += box_iou(est.bbox, c.bbox) > 0.6 and angle_error_deg(est.pose.azimuth_deg, c.pose.azimuth_deg) < 15
    assert hits >= 3


@pytest.mark.slow
def test_recover_pose_without_bbox_on_clutter_and_confident_fits_are_right(templates):
    """No bbox, cluttered backgrounds: up to BOX_FITS located boxes are fitted until one is
    confident (``choice_cost`` below ``CONFIDENT_COST``). Measured on these 8: 5 right (IoU
    > 0.9, azimuth within 15 deg), and every confident fit was right; the 3 misses tried all
    boxes and stayed above the threshold (the cost tells the caller when to distrust a fit)."""
    from engine.pose.no_box import CONFIDENT_COST

    hits, confident_misses = 0, 0
    for seed in range(20, 28):
        c = random_case(np.random.default_rng(seed), templates, 320, 240)
        est = recover_pose(c.image, c.K, templates=templates)
        right = (
            box_iou(est.bbox, c.bbox) > 0.6
            and est.model == c.template.id
            and angle_error_deg(est.pose.azimuth_deg, c.pose.azimuth_deg) < 15
        )
        hits += right
        confident_misses += (est.details["choice_cost"] < CONFIDENT_COST) and not right
        assert len(est.details["boxes_tried"]) >= 2  # located boxes, then the fitted ones
    assert hits >= 4
    assert confident_misses == 0


@pytest.mark.slow
def test_two_vehicles_are_both_reported_as_candidates(templates):
    """Two of our renders side by side, no box: the candidates list (the fit first, every box
    distinct) covers both vehicles (best IoU >= 0.3 with each) in most scenes. Measured on
    seeds 3-12 (numpy 2.4, OpenCV 5.1): 7 of 10, the best IoUs 0.77 / 0.53, 0.91 / 0.93,
    0.00 / 0.91, 0.67 / 0.19, 0.89 / 0.97, 0.59 / 0.94, 0.11 / 0.85, 0.98 / 0.53, 0.97 / 0.87,
    0.92 / 0.85 (three seeds alone, 5-7, had drawn other scenes with older packages)."""
    both = 0
    for seed in range(3, 13):
        rng = np.random.default_rng(seed)
        a, b = (random_case(rng, templates, 320, 240, width_frac=(0.5, 0.7)) for _ in range(2))
        img = np.concatenate([a.image, b.image], axis=1)
        boxes = [list(a.bbox), [b.bbox[0] + 320, *b.bbox[1:]]]
        est = recover_pose(img, Intrinsics.default(640, 240), templates=templates)
        cands = est.details["candidates"]
        assert 2 <= len(cands) <= 6
        assert cands[0]["bbox"] == [float(v) for v in est.bbox] and cands[0]["fitted"]
        assert all(box_iou(p["bbox"], q["bbox"]) < 0.5 for i, p in enumerate(cands) for q in cands[:i])
        both += all(max(box_iou(c["bbox"], t) for c in cands) >= 0.3 for t in boxes)
    assert both >= 6
