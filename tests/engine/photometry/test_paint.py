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
    ACHROMATIC_QUANTILE,
    ACHROMATIC_TONE,
    GAIN_KNEE,
    INCIDENCE_GAIN,
    SATURATION_RAMP,
    SPECULAR_SHARE,
    achromatic_level,
    chromatic_weight,
    colour_name,
    is_yellow,
    lightness,
    luminance,
    paint_colour,
    paint_estimate,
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


def _lift(y: float, gain: float, knee: float) -> float:
    return y + (gain - 1) * max(0.0, y - knee)


def _toned(y: float) -> float:
    """The achromatic level of faces that all read luminance ``y`` (the tone curve alone)."""
    return achromatic_level(np.array([y]), np.ones(1))


def test_lightness_round_trip():
    assert float(lightness(0.214)) == pytest.approx(53.38, abs=0.01)
    assert float(lightness(0.008)) == pytest.approx(7.23, abs=0.01)  # the linear toe
    y = np.array([0.0, 0.001, 0.008856, 0.05, 0.603, 1.0])
    assert np.allclose(luminance(lightness(y)), y, atol=1e-12)


def test_feature_achromatic_tone_curve():
    knots, levels = (np.array(v) for v in zip(*ACHROMATIC_TONE))
    assert knots[0] == 0 and knots[-1] == 100 and np.all(np.diff(knots) > 0)
    assert np.all(np.diff(levels) >= 0)  # monotone: a lighter reading never gives a darker swatch
    # The flat top: every reading from 45 on lands where a white (L* 93) and a silver (71) are
    # both near (white and silver read alike there); a black's clear coat (under 20) stays dark.
    top = np.interp(np.arange(45, 101), knots, levels)
    assert top.min() >= 74 and top.max() <= 93
    assert np.interp(20, knots, levels) <= 10


def test_lit_side_and_reflection_removed():
    # Grey body faces: half lit (0.5), half in shadow (0.2); a glint (1.0); black windows.
    vals = np.array([[0.5, 0.5, 0.5]] * 5 + [[0.2, 0.2, 0.2]] * 5 + [[1.0, 1.0, 1.0]] + [[0.0, 0.0, 0.0]] * 3)
    parts = np.array([PART_BODY] * 11 + [PART_WINDOW] * 3)
    c = paint_colour(vals, np.ones(14), parts)
    lit = float(srgb_decode(0.5))  # the lit side, not the mean nor the glint; achromatic: toned
    want = srgb_encode(_toned(lit))
    assert np.allclose(c, want, atol=0.03), (c, want)
    assert srgb_to_lab(c)[0] == pytest.approx(82.0, abs=0.5)  # the worked number: L* 53.4 read is a white
    # The same body under a bluish sky sheen that the windows show too: taken back off.
    sky = np.array([0.3, 0.4, 0.6])  # linear sheen on the windows; the body carries SPECULAR_SHARE of it
    lin = srgb_decode(vals)
    lin[:11] += SPECULAR_SHARE * sky
    lin[11:] = sky
    c_sheen = paint_colour(srgb_encode(lin), np.ones(14), parts)
    assert np.allclose(c_sheen, c, atol=0.03), (c_sheen, c)
    # One channel has no saturation: the chromatic (former) lift.
    nir = paint_colour(vals[:, :1], np.ones(14), parts)[0]
    assert nir == pytest.approx(float(srgb_encode(_lift(lit, INCIDENCE_GAIN, GAIN_KNEE))), abs=0.03)
    # A body that reads L* 15 (a black paint's clear coat) goes darker: 15 * 5 / 20 = L* 3.75.
    dark = float(srgb_encode(luminance(15.0)))
    black = srgb_to_lab(paint_colour(np.clip(vals, 0, dark), np.ones(14), parts))[0]
    assert black == pytest.approx(3.75, abs=0.3)


@pytest.mark.parametrize(
    ("lit", "name", "light_scale"),
    [((0.5, 0.05, 0.05), "red", False), ((0.25, 0.17, 0.005), "yellow", True), ((0.03, 0.08, 0.5), "blue", False)],
)
def test_feature_chromatic_paint_reads_the_lit_side(lit, name, light_scale):
    # Lit and shadowed faces of a saturated paint: the lit side's luminance, stretched only
    # above the chromatic knee (red's 0.15 and blue's 0.10 stay); a yellow hue (luminance
    # 0.17) takes the achromatic tone curve, up to the brightest its hue allows. The hue kept.
    lit = np.asarray(lit)
    lin = np.vstack([[lit] * 6 + [0.4 * lit] * 4 + [[0.0, 0.0, 0.0]] * 3])
    parts = np.array([PART_BODY] * 10 + [PART_WINDOW] * 3)
    c = paint_colour(srgb_encode(lin), np.ones(13), parts)
    y_lit = float(lit @ [0.2126, 0.7152, 0.0722])
    if light_scale:
        want = _toned(weighted_percentile(np.r_[[y_lit] * 6, [0.4 * y_lit] * 4], np.ones(10), ACHROMATIC_QUANTILE))
    else:
        want = _lift(y_lit, INCIDENCE_GAIN, GAIN_KNEE)
    want = min(want, y_lit / float(lit.max()))  # no channel above 1
    assert float(srgb_decode(c) @ [0.2126, 0.7152, 0.0722]) == pytest.approx(want, rel=0.05)
    assert colour_name(srgb_to_lab(c)) == name
    assert is_yellow(srgb_to_lab(c)) == light_scale


def test_feature_chromatic_hue_from_its_saturated_faces():
    # A yellow body of which a third of the faces the template calls body sit on a grey
    # (a black roof under the sky's sheen, the road): the hue is the yellow faces' own.
    yellow, grey = np.array([0.6, 0.4, 0.02]), np.array([0.3, 0.3, 0.3])  # linear, one luminance band
    lin = np.vstack([[yellow] * 8 + [grey] * 4 + [[0.0, 0.0, 0.0]] * 3])
    parts = np.array([PART_BODY] * 12 + [PART_WINDOW] * 3)
    c = srgb_decode(paint_colour(srgb_encode(lin), np.ones(15), parts))
    assert np.allclose(c / c.sum(), yellow / yellow.sum(), atol=0.01), (c / c.sum(), yellow / yellow.sum())
    mixed = (8 * yellow + 4 * grey) / 12  # what the middle tones' mean alone would give
    assert 1 - c.min() / c.max() > 1 - mixed.min() / mixed.max() + 0.15  # 0.97 against 0.77


def test_chromatic_weight_ramp():
    assert chromatic_weight([0.2, 0.2, 0.21]) == 0.0
    assert chromatic_weight([0.39, 0.004, 0.004]) == 1.0
    lo, hi = SATURATION_RAMP
    mid = (lo + hi) / 2  # saturation halfway along the ramp: half chromatic
    assert chromatic_weight([1.0, 1.0 - mid, 1.0 - mid]) == pytest.approx(0.5)
    assert chromatic_weight([0.7]) == 1.0


def test_exception_nothing_seen_is_null():
    vals = np.full((4, 3), np.nan)
    assert paint_json(vals, np.zeros(4), np.zeros(4, int)) == {"lab": [None, None, None], "name": None}


def test_weighted_percentile():
    assert weighted_percentile(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.0, 2.0]), 50) == pytest.approx(7 / 3)
    assert weighted_percentile(np.array([5.0]), np.array([3.0]), 90) == 5.0


def test_feature_two_scales_swatch_and_comparison():
    # A white-ish and a silver-ish reading (lit faces at L* 60 and 40, black windows): the
    # swatch's tone curve puts them at L* 86 and 72 (a person's best guess for each), the
    # comparison scale keeps them apart (the former stretch: L* 99.6 and 62.9).
    parts = np.array([PART_BODY] * 10 + [PART_WINDOW] * 3)

    def faces(L):
        grey = float(srgb_encode(luminance(L)))
        return np.array([[grey] * 3] * 10 + [[0.0] * 3] * 3)

    swatch = [srgb_to_lab(paint_colour(faces(L), np.ones(13), parts))[0] for L in (60.0, 40.0)]
    compared = [
        srgb_to_lab(paint_estimate(faces(L), np.ones(13), parts, for_comparison=True)[0])[0] for L in (60.0, 40.0)
    ]
    assert swatch == pytest.approx([86.0, 72.0], abs=0.5)  # 60 -> 80 + 10 * 12 / 20; 40 -> 72
    assert compared == pytest.approx([99.6, 62.9], abs=0.5)
    assert abs(compared[0] - compared[1]) > 2 * abs(swatch[0] - swatch[1])
