"""The colour cue's API (engine.evidence.colour): CIEDE2000 against Sharma et al.'s published
pairs, paints of synthetic fits, unknown paints compared as NaN."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from engine.evidence.colour import UNKNOWN, Paint, colour_distance, delta_e2000, paint_of
from engine.matching.fit import fit_image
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
