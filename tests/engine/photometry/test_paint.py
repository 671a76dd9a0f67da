"""The contract's paint (engine.photometry.paint): the body as photographed, lit side,
white-balanced, in CIELAB with a name. Known-pose fits of synthetic renders: a white car gets a
light swatch and a black one a dark one (the albedo, on the light's free scale, drew both in
any shade), a red car a red one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.mesh import PART_BODY
from engine.matching.fit import fit_image
from engine.photometry.paint import colour_name, paint_colour, srgb_to_lab
from tests.app.conftest import render_shot


def _paint(albedo):
    shot = render_shot(albedo=albedo, size=(320, 240))
    fit = fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json))
    return fit.to_json()["paint"], fit


@pytest.mark.parametrize(
    ("albedo", "lightness", "name"),
    [
        ((0.85, 0.85, 0.85), (60, 100), ("white", "silver")),
        ((0.04, 0.04, 0.04), (0, 30), ("black",)),
        ((0.7, 0.1, 0.1), (20, 70), ("red",)),
    ],
)
def test_paint_reads_as_the_car(albedo, lightness, name):
    paint, _ = _paint(albedo)
    assert set(paint) == {"lab", "name"} and len(paint["lab"]) == 3
    assert lightness[0] <= paint["lab"][0] <= lightness[1], paint
    assert paint["name"] in name, paint


def test_lab_and_names():
    assert np.allclose(srgb_to_lab([1, 1, 1]), [100, 0, 0], atol=1e-3)
    assert np.allclose(srgb_to_lab([0.5, 0.5, 0.5]), [53.39, 0, 0], atol=0.01)
    for rgb, name in (
        ((0.92, 0.92, 0.9), "white"),
        ((0.66, 0.68, 0.67), "silver"),
        ((0.2, 0.21, 0.22), "grey"),
        ((0.04, 0.04, 0.04), "black"),
        ((0.68, 0.05, 0.05), "red"),
        ((0.07, 0.19, 0.57), "blue"),
        ((0.89, 0.76, 0.08), "yellow"),
        ((0.08, 0.34, 0.15), "green"),
    ):
        assert colour_name(srgb_to_lab(rgb)) == name, (rgb, srgb_to_lab(rgb))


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
