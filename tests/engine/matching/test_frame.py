"""A large image fitted reduced and told in its own pixels (engine.matching.frame): the round
trip of boxes and intrinsics, and a fit of a 2.5x render that agrees with the fit of the render."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from engine.core.camera import Intrinsics
from engine.core.errors import InputError
from engine.matching.frame import box_into, fit_out_of, intrinsics_into, reduced_size, rescaled

# --- smoke ----------------------------------------------------------------------------------


def test_reduced_size_worked_numbers():
    s, w, h = reduced_size(7300, 5475, 1600)
    assert (w, h) == (1600, 1200) and s == pytest.approx(1600 / 7300)
    assert reduced_size(640, 480, 1600) == (1.0, 640, 480)
    s, w, h = reduced_size(8192, 32, 1600)  # the short side stays usable
    assert h == 32 and w == 8192


def test_boxes_and_intrinsics_round_trip():
    s = 1600 / 7300
    assert box_into("3075,2007,3080,1483", s) == pytest.approx([674.0, 439.9, 675.1, 325.0], abs=0.1)
    assert box_into(None, s) is None
    with pytest.raises(InputError, match="bbox must be four numbers"):
        box_into("nonsense", s)
    K = intrinsics_into("8760,8760,3649.5,2737", s, 7300, 5475)
    assert (K.fx, K.cx) == pytest.approx((1920.0, 799.5))
    back = K.scaled(1 / s)
    assert (back.fx, back.cx, back.cy) == pytest.approx((8760.0, 3649.5, 2737.0))


# --- feature --------------------------------------------------------------------------------


def test_a_large_render_fitted_reduced_matches_the_small_fit(monkeypatch):
    from engine.core.sh import sh_from_light
    from engine.matching.fit import fit_image
    from engine.sim.synth import render_image
    from engine.templates.registry import get_template

    t = get_template("sedan")
    small = Intrinsics.default(320, 240)
    from engine.core.camera import look_at

    pose = look_at(35.0, 12.0, 9.0, target=(0.0, 0.0, t.dimensions_m[2] / 2))
    sh = sh_from_light(np.array([0.3, -0.6, -0.7]), [1.0] * 3, [0.3] * 3)
    img = render_image(t, pose, small, np.array([0.7, 0.12, 0.1]), sh, background="gradient", seed=0).image
    big = cv2.resize(img, (800, 600), interpolation=cv2.INTER_CUBIC)  # the "photo", 2.5x
    s = 320 / 800
    reduced = cv2.resize(big, (320, 240), interpolation=cv2.INTER_AREA)
    fit = fit_image(reduced, bbox=box_into([100, 60, 500, 420], s))
    out = fit_out_of(fit, s, 800, 600)
    assert out.intrinsics.width == 800 and out.intrinsics.fx == pytest.approx(1.2 * 800)
    assert out.bbox == tuple(int(round(v / s)) for v in fit.bbox)
    assert out.pose is fit.pose or np.allclose(out.pose.R, fit.pose.R)
    back = rescaled(out, s, 320, 240)
    assert back.bbox == fit.bbox and back.intrinsics.fx == pytest.approx(fit.intrinsics.fx)
    assert out.model == "sedan" and abs((out.pose.azimuth_deg - 35.0 + 180) % 360 - 180) < 15
    assert math.isfinite(out.to_json()["intrinsics"]["cx"])
