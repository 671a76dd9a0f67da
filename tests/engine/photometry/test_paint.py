"""The contract's paint (engine.photometry.paint): the body as photographed, lit side, the
windows' clear-coat reflection taken off, in CIELAB with a name. Known-pose fits of synthetic
renders: a white car gets a light swatch and a black one a dark one (the albedo, on the
light's free scale, drew both in any shade), a red car a red one."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.mesh import PART_BODY, PART_WINDOW
from engine.matching.fit import fit_image
from engine.photometry.paint import (
    GAIN_KNEE,
    INCIDENCE_GAIN,
    SPECULAR_SHARE,
    colour_name,
    paint_colour,
    paint_json,
    srgb_decode,
    srgb_encode,
    srgb_to_lab,
    weighted_percentile,
)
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


def test_lit_side_and_reflection_removed():
    # Body faces: half lit (0.8 grey), half in shadow (0.2); a glint (1.0); black windows.
    vals = np.array([[0.8, 0.8, 0.8]] * 5 + [[0.2, 0.2, 0.2]] * 5 + [[1.0, 1.0, 1.0]] + [[0.0, 0.0, 0.0]] * 3)
    parts = np.array([PART_BODY] * 11 + [PART_WINDOW] * 3)
    c = paint_colour(vals, np.ones(14), parts)
    lit = float(srgb_decode(0.8))  # the lit side, not the mean 0.53 nor the glint; lifted
    want = srgb_encode(lit + (INCIDENCE_GAIN - 1) * (lit - GAIN_KNEE))
    assert np.allclose(c, want, atol=0.03), (c, want)
    # The same body under a bluish sky sheen that the windows show too: taken back off.
    sky = np.array([0.3, 0.4, 0.6])  # linear sheen on the windows; the body carries SPECULAR_SHARE of it
    lin = srgb_decode(vals)
    lin[:11] += SPECULAR_SHARE * sky
    lin[11:] = sky
    c_sheen = paint_colour(srgb_encode(lin), np.ones(14), parts)
    assert np.allclose(c_sheen, c, atol=0.03), (c_sheen, c)
    assert paint_colour(vals[:, :1], np.ones(14), parts)[0] == pytest.approx(float(want), abs=0.03)
    # A dark body (below the knee) is not lifted: sRGB 0.3 (linear 0.073) stays.
    assert np.allclose(paint_colour(np.clip(vals, 0, 0.3), np.ones(14), parts), 0.3, atol=0.02)


def test_exception_nothing_seen_is_null():
    vals = np.full((4, 3), np.nan)
    assert paint_json(vals, np.zeros(4), np.zeros(4, int)) == {"lab": [None, None, None], "name": None}


def test_weighted_percentile():
    assert weighted_percentile(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 2.0]), 50) == pytest.approx(7 / 3)
    assert weighted_percentile(np.array([5.0]), np.array([3.0]), 90) == 5.0
