"""The final choice's camera priors (box agreement, camera above the ground) and the placed
front/rear flips."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.pose.choice import BOX_IOU_OK, GROUND_WEIGHT, flipped_candidates, is_turned, prior_factor, projected_box
from engine.pose.coarse import Candidate, angle_diff
from engine.pose.library import aimed_pose
from engine.pose.work_frame import make_work_frame
from engine.templates.registry import get_template


@pytest.fixture(scope="module")
def scene():
    tpl = get_template("sedan")
    K = Intrinsics.default(320, 240)
    pose = aimed_pose(40.0, 15.0, 12.0, np.array([0.0, 0.0, 0.7]), K, (160.0, 120.0))
    box = projected_box(tpl, pose, K)
    img = np.random.default_rng(0).uniform(0, 1, (240, 320, 3)).astype(np.float32)
    return tpl, K, pose, box, make_work_frame(img, K, box)  # the work frame: the box 150 px across


# ---- feature ---------------------------------------------------------------------------


def test_a_pose_that_fills_its_box_has_no_penalty(scene):
    tpl, K, pose, box, wf = scene
    # A pose means the same in the caller's image and the work frame (only K differs).
    cand = Candidate(tpl, pose, None, 0.0)
    assert prior_factor(cand, wf) == pytest.approx(1.0, abs=1e-6)


def test_a_pose_half_the_box_is_penalised(scene):
    tpl, K, pose, box, wf = scene
    far = aimed_pose(40.0, 15.0, 24.0, np.array([0.0, 0.0, 0.7]), K, (160.0, 120.0))  # twice as far: 1/4 of the area
    f = prior_factor(Candidate(tpl, far, None, 0.0), wf)
    assert f > 1.0 + 2.0 * (BOX_IOU_OK - 0.35)


def test_a_camera_below_the_ground_is_penalised(scene):
    tpl, K, pose, box, wf = scene
    low = aimed_pose(40.0, -3.0, 12.0, np.array([0.0, 0.0, 0.0]), K, (160.0, 120.0))
    assert low.elevation_deg < 0
    f = prior_factor(Candidate(tpl, low, None, 0.0), wf)
    assert f >= 1.0 + GROUND_WEIGHT * (-low.elevation_deg) - 1e-9


def test_flips_are_placed_in_the_candidates_box(scene):
    tpl, K, pose, box, wf = scene
    flips = flipped_candidates(Candidate(tpl, pose, None, 0.0), wf)
    assert len(flips) == 3
    want = (180.0 - 40.0, 220.0, 320.0)
    for f, a in zip(flips, want):
        assert angle_diff(f.pose.azimuth_deg, a) <= 20
        bx = projected_box(tpl, f.pose, wf.K)
        # Placed by its box, not turned in place: its size is the candidate's within the grid.
        assert np.sqrt(bx[2] * bx[3]) == pytest.approx(np.sqrt(wf.box[2] * wf.box[3]), rel=0.25)


@pytest.mark.parametrize(
    ("a", "b", "turned"),
    [
        (200.0, 20.0, True),
        (140.0, 20.0, True),
        (160.0, 20.0, True),
        (95.0, 85.0, False),
        (30.0, 20.0, False),
        (-170.0, 10.0, True),
        (90.0, 20.0, False),
    ],
)
def test_turned_twins_are_the_other_ends_poses(a, b, turned):
    """a + 180 and 180 - a (within 35 deg) are the other end; a side view's mirror, 10 deg
    away, and a pose 70 deg round are not."""
    assert is_turned(a, b) is turned
