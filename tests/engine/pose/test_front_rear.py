"""Front or rear: the end features of a pose and the decision against its turned-round twin."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.core.sh import sh_from_light
from engine.pose.appearance import end_zones
from engine.pose.front_rear import (
    C_RED,
    FEATURES,
    A,
    C,
    decide,
    end_features,
    front_rear_json,
    front_rear_view,
    lamp_ends,
    twin_z,
)
from engine.pose.library import aimed_pose
from engine.sim.synth import render_image
from engine.templates.registry import get_template


def _scene(paint, lamp=(0.45, 0.0, 0.02), az=160.0):
    """A compact seen from behind-left with deep red tail lamps painted on its rear end zone
    and a dark grille with white head lamps on the front zone (where in sight); the true
    pose and its a + 180 turn about the origin."""
    from engine.render.renderer import get_renderer

    tpl = get_template("compact")
    K = Intrinsics.default(240, 180)
    pose = aimed_pose(az, 20.0, 6.0, np.array([0.0, 0.0, 0.7]), K, np.array([K.cx, K.cy]))
    sh = np.repeat(sh_from_light(np.array([0.3, -0.5, -0.8]), 0.8, 0.3), 3, axis=0)
    img = render_image(tpl, pose, K, paint, sh, background="grey", noise_std=0.0).image.copy()
    g = get_renderer().render(tpl.render, pose, K)
    zone = np.zeros(g.tri.shape, np.int8)
    hit = g.tri >= 0
    zone[hit] = end_zones(tpl.render)[g.tri[hit]]
    v = np.mgrid[0 : img.shape[0], 0 : img.shape[1]][0]
    for sgn in (-1, 1):
        m = zone == sgn
        if m.sum() == 0:
            continue
        rows = np.flatnonzero(m.any(axis=1))
        band = (
            m & (v > rows.min() + 0.3 * (rows.max() - rows.min())) & (v < rows.min() + 0.6 * (rows.max() - rows.min()))
        )
        img[band] = lamp if sgn == -1 else (0.05, 0.05, 0.05)
    turned = type(pose)(pose.R @ np.diag([-1.0, -1.0, 1.0]), pose.t)
    return img, tpl, K, pose, turned


# ---- smoke / cardinality -----------------------------------------------------------------


@pytest.mark.parametrize(("az", "view"), [(30.0, "front"), (-150.0, "rear"), (100.0, "side"), (180.0, "rear")])
def test_front_rear_view_sectors(az, view):
    assert front_rear_view(az) == view


def test_features_cover_every_name_and_grey_images_give_zero():
    tpl = get_template("sedan")
    K = Intrinsics.default(160, 120)
    pose = aimed_pose(30.0, 15.0, 9.0, np.array([0.0, 0.0, 0.7]), K, np.array([K.cx, K.cy]))
    f = end_features(np.full((120, 160, 1), 0.5, np.float32), tpl, pose, K)
    assert set(f) == set(FEATURES) | {"ends", "lamps", "lit", "paint"}
    assert all(v == 0.0 for v in f.values())


def test_front_rear_json_reads_a_stored_value_and_falls_back_to_the_pose():
    K = Intrinsics.default(160, 120)
    pose = aimed_pose(170.0, 15.0, 9.0, np.array([0.0, 0.0, 0.7]), K, np.array([K.cx, K.cy]))
    assert front_rear_json({"view": "front", "p": 0.8}, pose) == {"view": "front", "p": 0.8}
    assert front_rear_json(None, pose) == {"view": "rear", "p": None}


# ---- exception ---------------------------------------------------------------------------


def test_vehicle_behind_the_camera_gives_zero_features():
    tpl = get_template("sedan")
    K = Intrinsics.default(160, 120)
    pose = aimed_pose(30.0, 15.0, 9.0, np.array([0.0, 0.0, 0.7]), K, np.array([K.cx, K.cy]))
    behind = type(pose)(pose.R, pose.t * np.array([1.0, 1.0, -1.0]))
    f = end_features(np.full((120, 160, 3), 0.5, np.float32), tpl, behind, K)
    assert all(v == 0.0 for v in f.values())


# ---- feature -----------------------------------------------------------------------------


@pytest.mark.parametrize("paint", [(0.8, 0.8, 0.8), (0.55, 0.08, 0.08)], ids=["white", "red"])
def test_tail_lamps_make_the_turned_pose_put_its_front_on_red(paint):
    """Deep red lamps in the rear zone: the turn (its front where the lamps are) has more
    front redness than the true rear view, on white and on red paint alike."""
    img, tpl, K, pose, turned = _scene(paint)
    at_true, at_turn = end_features(img, tpl, pose, K), end_features(img, tpl, turned, K)
    assert at_turn["red"] > at_true["red"] + 0.02
    assert at_turn["deep"] >= at_true["deep"]


def test_decide_grows_with_the_twins_cost_and_caps_it():
    """p rises with the twin's cost over the winner's, caps at a twin 3x behind (or none),
    and a tie without lamps gives the fitted intercept's sigmoid."""
    assert decide(2.0, 2.0) == pytest.approx(1.0 / (1.0 + math.exp(-A)))
    assert decide(2.0, 3.0) > decide(2.0, 2.2) > decide(2.0, 2.0) > decide(2.0, 1.8)
    assert decide(2.0, math.inf) == pytest.approx(decide(1.0, 3.0))
    assert decide(2.0, 100.0) == pytest.approx(decide(2.0, math.inf))
    assert decide(math.inf, 2.0) == 0.5


def test_lamp_ends_worked_number_and_sign():
    win, twin = {"lamps": 0.04, "ends": -0.8}, {"lamps": 0.04, "ends": 0.8}
    assert lamp_ends(win, twin) == pytest.approx(math.tanh(2.0) * 1.6)  # the docstring's 1.54
    assert lamp_ends(twin, win) == pytest.approx(-lamp_ends(win, twin))
    assert lamp_ends({"lamps": 0.0, "ends": -0.8}, {"lamps": 0.0, "ends": 0.8}) == 0.0  # no lamps: no cue
    assert lamp_ends({**win, "paint": 0.4}, {**twin, "paint": 0.4}) == 0.0  # red paint: only lit lamps count
    red_win, red_twin = {"lit": 0.005, "ends": 0.6, "paint": 0.4}, {"lit": 0.005, "ends": -0.8, "paint": 0.4}
    assert lamp_ends(red_win, red_twin) == pytest.approx(C_RED / C * math.tanh(0.25) * -1.4)  # the docstring's -0.117
    assert decide(2.0, 2.0, lamp_ends(twin, win)) < 0.5 < decide(2.0, 2.0, lamp_ends(win, twin))


def test_lamps_turn_a_front_answer_of_a_rear_view_round():
    """A white compact from behind-left with red tail lamps: the turned pose (its front
    towards the camera) as winner, the true rear view as twin, equal edge costs: the lamp cue
    says the twin, p below one half; the true pose as winner is kept."""
    img, tpl, K, pose, turned = _scene((0.8, 0.8, 0.8))
    f_true, f_turn = end_features(img, tpl, pose, K), end_features(img, tpl, turned, K)
    assert f_true["lamps"] > 0.005 and f_true["ends"] < 0.0 < f_turn["ends"]
    assert decide(2.0, 2.0, lamp_ends(f_turn, f_true)) < 0.5
    assert decide(2.0, 2.0, lamp_ends(f_true, f_turn)) > 0.5


def test_twin_z_sign_follows_the_cost_ratio():
    assert twin_z(2.0, 3.0) > 0.0 > twin_z(2.0, 1.5)


# ---- feature: red and maroon paint ---------------------------------------------------------


def test_a_shadow_on_maroon_paint_is_lamp_red_but_not_lit():
    """A dull red compact whose rear band is a shadow of its hue (darker than the paint):
    deep enough a red to count as ``lamps``, but none of it ``lit``, so the red-paint cue is
    silent and equal costs keep the winner either way."""
    img, tpl, K, pose, turned = _scene((0.6, 0.25, 0.25), lamp=(0.2, 0.0, 0.02))
    f_true, f_turn = end_features(img, tpl, pose, K), end_features(img, tpl, turned, K)
    assert f_true["paint"] > 0.2 and f_true["lamps"] > 0.005
    assert f_true["lit"] == 0.0 == f_turn["lit"]
    assert lamp_ends(f_turn, f_true) == 0.0


def test_lit_lamps_on_red_paint_turn_a_front_answer_round():
    """A red compact from behind with tail lamps brighter and more saturated than its paint:
    they count as ``lit``, and with equal costs the turned pose (its front where the lamps
    are) loses to the true rear view."""
    img, tpl, K, pose, turned = _scene((0.55, 0.08, 0.08), lamp=(0.95, 0.0, 0.0))
    f_true, f_turn = end_features(img, tpl, pose, K), end_features(img, tpl, turned, K)
    assert f_true["paint"] > 0.2 and f_true["lit"] > 0.005
    assert f_true["lit"] <= f_true["lamps"]
    assert decide(2.0, 2.0, lamp_ends(f_turn, f_true)) < 0.5 < decide(2.0, 2.0, lamp_ends(f_true, f_turn))
