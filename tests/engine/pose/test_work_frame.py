"""The work frame around a box, and vehicles cut by the image border (open sides, amodal
hypotheses, unseen pixels)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.pose import recover_pose
from engine.pose.work_frame import UNSEEN_FRAC, amodal_boxes, make_work_frame, open_reach, open_sides
from engine.sim.pose_cases import angle_error_deg, random_case
from engine.templates.registry import list_templates

# ---- smoke: the docstrings' worked numbers ---------------------------------------------


def test_open_sides_worked_number():
    assert open_sides((10, 0, 490, 275), 530, 433) == (False, True, False, False)
    assert open_sides((0, 0, 548, 255), 548, 274) == (True, True, True, False)
    assert open_sides((50, 40, 100, 80), 320, 240) == (False, False, False, False)


def test_open_reach_worked_number():
    assert open_reach((0, 10, 60, 40), (True, False, False, False), 1.5) == (-90.0, 10.0, 150.0, 40.0)
    assert open_reach((5, 0, 60, 40), (False, True, False, False), 0.5) == (5.0, -20.0, 60.0, 60.0)
    assert open_reach((0, 0, 60, 40), (True, True, True, False), 1.5) == (0.0, 0.0, 60.0, 40.0)


def test_amodal_boxes_worked_number():
    boxes = amodal_boxes((10, 0, 490, 275), 530, 433)
    assert boxes == [(10.0, 0.0, 490.0, 275.0), (10.0, -82.5, 490.0, 357.5), (10.0, -165.0, 490.0, 440.0)]


# ---- cardinality -----------------------------------------------------------------------


def test_a_box_inside_the_image_has_one_hypothesis():
    assert amodal_boxes((50, 40, 100, 80), 320, 240) == [(50.0, 40.0, 100.0, 80.0)]


def test_a_box_open_on_both_axes_stretches_each_and_both():
    boxes = amodal_boxes((0, 0, 548, 255), 548, 274)
    assert len(boxes) == 1 + 2 * 3  # x, y and both, at each of the two stretches
    for x, y, w, h in boxes[1:]:
        assert x <= 0 and y <= 0 and w >= 548 and h >= 255
        assert y + h == pytest.approx(255)  # the closed bottom side stays where it is


# ---- feature ---------------------------------------------------------------------------


def test_a_frame_reaching_past_the_image_marks_it_unseen():
    img = np.random.default_rng(0).uniform(0, 1, (120, 160, 3)).astype(np.float32)
    K = Intrinsics.default(160, 120)
    box = (20, 0, 100, 60)  # open at the top
    wf = make_work_frame(img, K, box, reach=(20, -60, 100, 120))
    assert wf.seen is not None and not wf.seen.all()
    ix, iy, iw, ih = wf.image_rect
    assert iy > 0  # the image starts below the frame's top: the frame reaches above it
    rows = wf.seen.any(axis=1)
    assert not rows[: int(iy) - 1].any() and rows[int(iy) + 1 :].all()
    for em, _, tau in wf.levels:
        unseen = ~_down(wf.seen, em.shape)
        assert not em.edges[unseen].any()
        assert em.odt[:, unseen].max() <= UNSEEN_FRAC * tau + 1e-6
    np.testing.assert_allclose(wf.to_work(box), wf.box, atol=1e-9)


def _down(mask, shape):
    import cv2

    return cv2.resize(mask.astype(np.uint8), shape[::-1], interpolation=cv2.INTER_NEAREST) > 0


def test_the_frame_without_reach_is_unchanged():
    img = np.random.default_rng(1).uniform(0, 1, (120, 160, 3)).astype(np.float32)
    K = Intrinsics.default(160, 120)
    a = make_work_frame(img, K, (40, 30, 80, 50))
    assert a.seen is None
    assert a.image_rect[0] <= 0 and a.image_rect[1] <= 0


def _cut_errors(seed: int, elevation, side: str, frac: float) -> np.ndarray:
    """Azimuth errors (deg) on 12 of our renders with ``frac`` of the vehicle's height
    (``side`` "top") or width ("left") cut off by the image border; each fit's box is the
    visible part, open on ``side`` (and where it reaches another border, there too)."""
    templates = list_templates()
    rng = np.random.default_rng(seed)
    errs = []
    while len(errs) < 12:
        c = random_case(rng, templates, 320, 240, width_frac=(0.5, 0.7), elevation=elevation)
        x, y, w, h = c.bbox
        if side == "top":
            cut = int(round(y + frac * h))
            img, box = c.image[cut:], (x, 0, w, y + h - cut)
            K = Intrinsics(c.K.fx, c.K.fy, c.K.cx, c.K.cy - cut, c.K.width, img.shape[0])
        else:
            cut = int(round(x + frac * w))
            img, box = c.image[:, cut:], (0, y, x + w - cut, h)
            K = Intrinsics(c.K.fx, c.K.fy, c.K.cx - cut, c.K.cy, img.shape[1], c.K.height)
        est = recover_pose(img, K, bbox=box, templates=templates)
        assert est.details["truncated"] and side in est.details["open_sides"]
        errs.append(angle_error_deg(est.pose.azimuth_deg, c.pose.azimuth_deg))
    return np.array(errs)


@pytest.mark.slow
def test_vehicles_cut_at_the_top_border_keep_their_pose():
    """Our renders with the top 35 % of the vehicle cut off by the image border (a close
    traffic camera's crop): the box of the visible part touches the top, and the fit finds
    the pose of the whole vehicle. Measured on these 12: 10 within 20 deg (8 when the box is
    taken as the whole vehicle, amodal hypotheses off; on 16: 14 against 10)."""
    errs = _cut_errors(11, (15.0, 35.0), "top", 0.35)
    assert np.mean(errs <= 20) >= 0.75, errs  # 9 of 12


@pytest.mark.slow
def test_vehicles_cut_deep_at_the_left_border_are_not_squeezed_into_the_visible_part():
    """Our renders with 60 % of the vehicle's width cut off by the left image border: every
    view is also placed by the box's closed sides alone (its height fills the box, its right
    side on the box's; engine.pose.coarse.anchored_layout) in a frame reaching past the border
    (OPEN_REACH). Measured on these 12: 11 within 20 deg (4 with only the stretched hypotheses,
    which reach 1.6x the visible width while these vehicles are 2.5x; cut on the right, seed
    22: 9 against 2)."""
    errs = _cut_errors(21, (8.0, 30.0), "left", 0.6)
    assert np.sum(errs <= 20) >= 9, errs  # 11 of 12
