"""The colour cue's API (engine.evidence.colour): CIEDE2000 against Sharma et al.'s published
pairs, paints of synthetic fits, unknown paints compared as NaN, and a round trip of the
estimate through a clear-coated body with known albedo under two light strengths."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from engine.core.mesh import PART_BODY, PART_WINDOW
from engine.evidence.colour import CUE_KL, NIR_TRUST, UNKNOWN, Paint, colour_distance, delta_e2000, paint_of
from engine.matching.fit import fit_image
from engine.photometry.paint import (
    ACHROMATIC_QUANTILE,
    GAIN_KNEE,
    INCIDENCE_GAIN,
    LIGHT_QUANTILE,
    SPECULAR_SHARE,
    achromatic_level,
    chromatic_weight,
    paint_colour,
    srgb_encode,
    srgb_to_lab,
)
from tests.app.conftest import render_shot

# Sharma, Wu & Dalal (2005), table 1: pairs 1, 7, 13, 17, 25 with their ΔE00.
SHARMA = [
    ((50.0, 2.6772, -79.7751), (50.0, 0.0, -82.7485), 2.0425),
    ((50.0, 0.0, 0.0), (50.0, -1.0, 2.0), 2.3669),
    ((50.0, 2.4900, -0.0010), (50.0, -2.4900, 0.0011), 7.2195),
    ((50.0, 2.5, 0.0), (73.0, 25.0, -18.0), 27.1492),
    ((60.2574, -34.0099, 36.2677), (60.4626, -34.1751, 39.4387), 1.2644),
]


def test_smoke_delta_e2000_matches_sharma():
    a = np.array([p[0] for p in SHARMA])
    b = np.array([p[1] for p in SHARMA])
    assert np.allclose(delta_e2000(a, b), [p[2] for p in SHARMA], atol=1e-4)
    assert np.allclose(delta_e2000(b, a), [p[2] for p in SHARMA], atol=1e-4)  # symmetric


def test_exception_unknown_paint_is_nan():
    grey = Paint(np.array([50.0, 0, 0]), np.full(3, 0.47), "grey", 1.0)
    assert math.isnan(colour_distance(UNKNOWN, grey))
    assert colour_distance(grey, grey) == pytest.approx(0.0)
    nir = Paint(np.array([50.0, 0, 0]), np.full(3, 0.47), "grey", 0.5, channels=1)
    assert math.isnan(colour_distance(grey, nir))  # a NIR grey says nothing about a visible colour


def test_feature_lightness_factor_halves_lightness_only():
    white, grey = np.array([100.0, 0, 0]), np.array([53.39, 0, 0])
    assert float(delta_e2000(white, grey, kL=CUE_KL)) == pytest.approx(float(delta_e2000(white, grey)) / CUE_KL)
    red, blue = np.array([50.0, 60, 40]), np.array([50.0, 20, -60])  # same lightness: kL changes nothing
    assert float(delta_e2000(red, blue, kL=CUE_KL)) == pytest.approx(float(delta_e2000(red, blue)))


def test_cardinality_vectorised_shapes():
    lab = np.zeros((4, 5, 3))
    lab[..., 0] = np.linspace(0, 100, 5)
    assert delta_e2000(lab, lab[:, ::-1]).shape == (4, 5)


def test_feature_paint_of_white_and_black_fits():
    paints = {}
    for name, albedo in (("white", (0.85, 0.85, 0.85)), ("black", (0.04, 0.04, 0.04))):
        shot = render_shot(albedo=albedo, size=(320, 240))
        fit = fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json))
        p = paint_of(fit)
        assert p is paint_of(fit)  # memoised
        assert p.known and 0 < p.reliability <= 1
        paints[name] = p
    assert paints["white"].lab[0] > 60 > 30 > paints["black"].lab[0]
    assert colour_distance(paints["white"], paints["black"]) > 30


def _faces(albedo, light, sky, n=60, seed=0):
    """Per-face sRGB colours of a clear-coated body (diffuse albedo x light over a spread of
    shading, plus SPECULAR_SHARE of the sky the windows reflect) and of its windows."""
    rng = np.random.default_rng(seed)
    shade = rng.uniform(0.2, 1.0, n)[:, None]  # cosines: lit side to shadowed side
    body = np.asarray(albedo) * light * shade + SPECULAR_SHARE * np.asarray(sky)
    win = np.tile(sky, (12, 1)) * rng.uniform(0.9, 1.1, (12, 1))
    vals = srgb_encode(np.vstack([body, win]))
    parts = np.array([PART_BODY] * n + [PART_WINDOW] * 12)
    return vals, np.full(n + 12, 5), parts


@pytest.mark.parametrize("albedo", [(0.8, 0.8, 0.78), (0.45, 0.04, 0.04), (0.003, 0.003, 0.004)])
def test_feature_round_trip_two_light_strengths(albedo):
    # Known albedo, known reflecting surface (the windows show the sky the clear coat mirrors).
    # Under the light strength it was photographed at, the paint is the albedo lit at the
    # LIGHT_QUANTILE percentile of its shading, lifted by the incidence gain (a chromatic
    # paint), or lit at the ACHROMATIC_QUANTILE and read through the tone curve (ΔE2000 <= 4);
    # under a 1.25x brighter light (sky too) the hue stays (ΔE2000 <= 8: L* follows the
    # exposure, the documented limit).
    lab = {}
    for light in (1.0, 1.25):
        vals, cnt, parts = _faces(albedo, light, sky=np.array([0.25, 0.3, 0.45]) * light)
        lab[light] = srgb_to_lab(paint_colour(vals, cnt, parts))
    shades = np.random.default_rng(0).uniform(0.2, 1.0, 60)
    if chromatic_weight(albedo) == 1.0:
        lit = np.asarray(albedo) * np.percentile(shades, LIGHT_QUANTILE)
        y = float(lit @ [0.2126, 0.7152, 0.0722])
        want = srgb_to_lab(srgb_encode(lit * (y + (INCIDENCE_GAIN - 1) * max(0.0, y - GAIN_KNEE)) / y))
    else:  # achromatic: the tone curve's L*, the albedo's own (near-neutral) chromaticity
        lit = np.asarray(albedo) * np.percentile(shades, ACHROMATIC_QUANTILE)
        y = float(lit @ [0.2126, 0.7152, 0.0722])
        want = srgb_to_lab(srgb_encode(lit * achromatic_level(np.array([y]), np.ones(1)) / y))
    assert float(delta_e2000(lab[1.0], want)) <= 4.0, (lab[1.0], want)
    assert float(delta_e2000(lab[1.0], lab[1.25])) <= 8.0, lab


def test_feature_black_under_sky_reads_dark_and_white_light():
    sky = np.array([0.3, 0.35, 0.5])
    black = srgb_to_lab(paint_colour(*_faces((0.003, 0.003, 0.004), 1.0, sky)))
    white = srgb_to_lab(paint_colour(*_faces((0.8, 0.8, 0.78), 1.0, sky)))
    assert black[0] < 15 < 80 < white[0], (black, white)


def test_cardinality_nir_paint_is_lightness_only():
    shot = render_shot(albedo=(0.8, 0.8, 0.8), size=(320, 240), spectrum="nir")
    fit = fit_image(shot.image, "nir", model=shot.model, pose=json.loads(shot.pose_json))
    p = paint_of(fit)
    assert p.channels == 1 and p.known and p.lab.shape == (3,)
    assert p.lab[1] == 0.0 and p.lab[2] == 0.0
    assert 0 < p.reliability <= NIR_TRUST


def test_feature_reliability_follows_pose_confidence():
    shot = render_shot(albedo=(0.7, 0.1, 0.1), size=(320, 240))
    fit = fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json))
    sure = paint_of(replace(fit, confidence=1.0, _cache={}))
    unsure = paint_of(replace(fit, confidence=0.2, _cache={}))
    assert np.allclose(sure.lab, unsure.lab)  # the same colour, trusted less
    assert unsure.reliability == pytest.approx(0.6 * sure.reliability)


@pytest.mark.parametrize(("albedo", "name"), [((0.85, 0.85, 0.85), "white"), ((0.7, 0.1, 0.1), "red")])
def test_feature_rendered_round_trip_two_light_strengths(albedo, name):
    # A template rendered with a known albedo (windows, wheels and lights in their own fixed
    # albedos: the known reference surfaces) under a light and the same light 1.25x brighter,
    # fitted at the known pose: the same colour name both times and ΔE2000 <= 10 between them
    # (the estimate's scale is the exposure: 1.25x the light moves L* by ~8, the hue stays).
    from engine.core.camera import Intrinsics, look_at
    from engine.core.sh import sh_from_light
    from engine.sim.synth import render_image
    from engine.templates.registry import get_template

    t = get_template("sedan")
    K = Intrinsics.default(320, 240)
    pose = look_at(35.0, 12.0, 9.0, target=(0.0, 0.0, t.dimensions_m[2] / 2))
    paints = []
    for strength in (0.8, 1.0):
        sh = sh_from_light(np.array([0.3, -0.6, -0.7]), [strength] * 3, [0.3 * strength] * 3)
        img = render_image(t, pose, K, albedo, sh, background="gradient", noise_std=0.01).image
        fit = fit_image(img, "visible", model="sedan", pose={"R": pose.R.tolist(), "t": pose.t.tolist()})
        paints.append(paint_of(fit))
    assert [p.name for p in paints] == [name, name], paints
    assert colour_distance(*paints) <= 10.0, paints
    assert paints[1].lab[0] > paints[0].lab[0]  # the brighter light reads lighter, as stated
