"""The swatch colour (engine.photometry.paint): the body as photographed, lit side, white-balanced.
Known-pose fits of synthetic renders: a white car gets a light swatch and a black one a dark
one (the albedo, on the light's free scale, drew both in any shade), a red car a red one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.mesh import PART_BODY
from engine.matching.fit import fit_image
from engine.photometry.paint import paint_colour
from tests.app.conftest import render_shot


def _paint(albedo):
    shot = render_shot(albedo=albedo, size=(320, 240))
    fit = fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json))
    return fit.to_json()["paint"], fit


@pytest.mark.parametrize(("albedo", "check"), [
    ((0.85, 0.85, 0.85), lambda c: min(c) > 0.5),
    ((0.04, 0.04, 0.04), lambda c: max(c) < 0.25),
    ((0.7, 0.1, 0.1), lambda c: c[0] > 2 * c[1] and c[0] > 2 * c[2]),
])
def test_paint_reads_as_the_car(albedo, check):
    paint, _ = _paint(albedo)
    assert len(paint) == 3 and all(0 <= v <= 1 for v in paint)
    assert check(paint), paint


def test_lit_band_and_white_balance():
    # Body faces: half lit (0.8 grey), half in shadow (0.2); a glint (1.0) and a window (0.0).
    vals = np.array([[0.8, 0.8, 0.8]] * 5 + [[0.2, 0.2, 0.2]] * 5 + [[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    parts = np.array([PART_BODY] * 11 + [PART_BODY + 1])
    grey_light = np.tile([1.0] + [0.0] * 8, (3, 1))
    c = paint_colour(vals, np.ones(12), parts, grey_light)
    assert np.allclose(c, 0.8, atol=0.05), c  # the lit side, not the mean 0.53 nor the glint
    warm = grey_light * np.array([[1.1], [1.0], [0.9]])  # a warm light: the swatch is balanced back
    c_warm = paint_colour(vals * np.array([1.1, 1.0, 0.9]), np.ones(12), parts, warm)
    assert np.allclose(c_warm, c, atol=0.02), (c_warm, c)
    assert paint_colour(vals[:, :1], np.ones(12), parts, grey_light[:1])[0] == pytest.approx(0.8, abs=0.05)
