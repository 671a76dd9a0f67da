"""Appearance consistency (albedo x SH on the body, dark windows) against front/rear flips."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.core.sh import sh_from_light
from engine.pose.appearance import appearance_residual, shading_factor
from engine.pose.library import aimed_pose
from engine.sim.synth import render_image
from engine.templates.registry import get_template


def _view(tpl, az, K):
    return aimed_pose(
        az, 15.0, 2.2 * tpl.dimensions_m[0], np.array([0.0, 0.0, tpl.dimensions_m[2] / 2]), K, np.array([K.cx, K.cy])
    )


# ---- smoke / cardinality -----------------------------------------------------------------


def test_off_screen_pose_has_infinite_residual():
    tpl = get_template("sedan")
    K = Intrinsics.default(160, 120)
    pose = _view(tpl, 60.0, K)
    behind = type(pose)(pose.R, pose.t * np.array([1.0, 1.0, -1.0]))  # vehicle behind the camera
    assert appearance_residual(np.full((120, 160, 3), 0.5, np.float32), tpl, behind, K) == (math.inf, math.inf)


def test_true_pose_shading_is_consistent():
    tpl = get_template("sedan")
    K = Intrinsics.default(320, 240)
    pose = _view(tpl, 60.0, K)
    sh = np.repeat(sh_from_light(np.array([0.3, -0.5, -0.8]), 0.7, 0.25), 3, axis=0)
    img = render_image(tpl, pose, K, np.array([0.6, 0.2, 0.2]), sh, background="grey", noise_std=0.0, seed=1).image
    res, ratio = appearance_residual(img, tpl, pose, K)
    # Measured 0.026 / 0.25 here: Lambertian body pixels are one albedo x SH, windows dark.
    assert res < 0.06 and ratio < 0.4


# ---- feature: the true view beats its flips ------------------------------------------------


@pytest.mark.parametrize("tid,az", [("sedan", 60.0), ("suv", 125.0), ("compact", 235.0), ("pickup", 300.0)])
def test_true_view_beats_front_rear_and_mirror_flips(tid, az):
    tpl = get_template(tid)
    K = Intrinsics.default(320, 240)
    rng = np.random.default_rng(int(az))
    sh = np.repeat(sh_from_light(np.array([rng.uniform(-1, 1), rng.uniform(-1, 0.2), -0.7]), 0.7, 0.25), 3, axis=0)
    img = render_image(
        tpl, _view(tpl, az, K), K, rng.uniform(0.2, 0.8, 3), sh, background="clutter", noise_std=0.02, seed=int(az)
    ).image
    costs = [shading_factor(img, tpl, _view(tpl, a, K), K) for a in (az, 180 - az, az + 180, -az)]
    assert int(np.argmin(costs)) == 0, costs


@pytest.mark.parametrize("az", [64.0, 150.0, 300.0])
def test_two_tone_roof_is_trimmed_not_a_misfit(az, monkeypatch):
    """A yellow compact with a black roof (a gallery confuser). Untrimmed, the roof is a
    misfit of one albedo x SH (measured residual 0.25-0.44 at the true view) and at 150 deg
    the rear flip even looked more consistent; trimmed, the true view's residual is
    0.03-0.05 and its cost the lowest of the four views."""
    import engine.pose.appearance as pa
    from engine.sim.galleries import SimVehicle, face_albedo, render_vehicle

    tpl = get_template("compact")
    K = Intrinsics.default(320, 240)
    veh = SimVehicle("y", "compact", (0.8, 0.65, 0.05), 0.7, (0.03, 0.03, 0.03), 0.05)
    sh = np.repeat(sh_from_light(np.array([0.4, -0.6, -0.7]), 0.7, 0.25), 3, axis=0)
    img, _ = render_vehicle(
        tpl,
        face_albedo(tpl, veh, "visible"),
        _view(tpl, az, K),
        K,
        sh,
        np.random.default_rng(3),
        background="gradient",
        noise_std=0.01,
    )
    views = [_view(tpl, a, K) for a in (az, 180 - az, az + 180, -az)]
    assert appearance_residual(img, tpl, views[0], K)[0] < 0.06
    costs = [shading_factor(img, tpl, v, K) for v in views]
    assert int(np.argmin(costs)) == 0, costs
    monkeypatch.setattr(pa, "KEEP_FRACTION", 1.0)
    assert appearance_residual(img, tpl, views[0], K)[0] > 0.2


def test_too_small_to_judge_gives_the_worst_finite_factor():
    """A 50 px sedan in a 1242 x 375 frame (KITTI's size) shows too little body once the
    frame is judged at 200 px: the factor is the worst, 2, for every view - finite, so the
    fit's model scores stay numbers - and the edges decide. Nothing in view: 2 as well."""
    tpl = get_template("sedan")
    K = Intrinsics(720.0, 720.0, 620.5, 187.0, 1242, 375)
    pose = aimed_pose(60.0, 8.0, 60.0, np.array([0.0, 0.0, tpl.dimensions_m[2] / 2]), K, np.array([400.0, 200.0]))
    sh = np.repeat(sh_from_light(np.array([0.3, -0.5, -0.8]), 0.7, 0.25), 3, axis=0)
    img = render_image(tpl, pose, K, np.array([0.6, 0.2, 0.2]), sh, background="grey", noise_std=0.0, seed=1).image
    assert appearance_residual(img, tpl, pose, K) == (math.inf, math.inf)
    assert shading_factor(img, tpl, pose, K) == 2.0
    behind = type(pose)(pose.R, pose.t * np.array([1.0, 1.0, -1.0]))
    assert shading_factor(img, tpl, behind, K) == 2.0


# ---- feature: tail lamps -------------------------------------------------------------------


def test_red_tail_lamps_favour_the_rear_view_even_when_they_fill_the_close_view():
    """A white car seen from behind at close range, lamp red painted at the outer sixths of its
    rear end zone: the lamps cover over a tenth of the body pixels (a traffic camera's crop),
    yet the lamp term favours the true rear view and penalises its front/rear turn. (With the
    body's own 0.9 quantile as the paint reference the lamps set that reference themselves and
    the term was 0.)"""
    from engine.core.mesh import PART_BODY
    from engine.pose.appearance import appearance_terms, end_zones
    from engine.render.renderer import get_renderer

    tpl = get_template("compact")
    K = Intrinsics.default(200, 150)
    pose = aimed_pose(180.0, 25.0, 6.0, np.array([0.0, 0.0, 0.7]), K, np.array([K.cx, K.cy]))
    sh = np.repeat(sh_from_light(np.array([0.3, -0.5, -0.8]), 0.8, 0.3), 3, axis=0)
    img = render_image(tpl, pose, K, (0.8, 0.8, 0.8), sh, background="grey", noise_std=0.0).image.copy()
    g = get_renderer().render(tpl.render, pose, K)
    zone = np.zeros(g.tri.shape, np.int8)
    hit = g.tri >= 0
    zone[hit] = end_zones(tpl.render)[g.tri[hit]]
    rear = zone == -1
    # Lamps: the outer sixths of the rear zone, over the middle half of its height.
    cols, rows = np.flatnonzero(rear.any(axis=0)), np.flatnonzero(rear.any(axis=1))
    sixth, quarter = (cols.max() - cols.min()) / 6, (rows.max() - rows.min()) / 4
    v, u = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    lamps = (
        rear
        & ((u < cols.min() + sixth) | (u > cols.max() - sixth))
        & (v > rows.min() + quarter)
        & (v < rows.max() - quarter)
    )
    img[lamps] = (0.55, 0.05, 0.05)
    share = lamps.sum() / (g.part == PART_BODY).sum()
    assert 0.1 < share < 0.25, share  # more than the 0.9 quantile leaves, less than red paint
    turned = type(pose)(pose.R @ np.diag([-1.0, -1.0, 1.0]), pose.t)  # the a + 180 turn about the origin
    _, _, at_rear = appearance_terms(img, tpl, pose, K)
    _, _, at_front = appearance_terms(img, tpl, turned, K)
    assert at_rear < -0.1
    assert at_front > at_rear + 0.2
