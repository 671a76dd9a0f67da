"""The cues of pairs of fits (engine.evidence.cues): one matrix call for a whole set equal to
the pairs one by one, failed fits missing every cue, reliabilities in [0, 1], the evidence
memoised per fit, and paints of two spectra never compared."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from engine.evidence.colour import CUE_KL, colour_distance, paint_of
from engine.evidence.cues import CUES, MISSING, FitEvidence, cue_matrices, evidence_matrices, fit_evidence, pair_cues
from engine.evidence.detail import detail_distance, detail_of
from engine.evidence.shape import shape_distance, shape_of
from engine.matching.fit import fit_image
from tests.app.conftest import render_shot


@pytest.fixture(scope="module")
def fits():
    """Three known-pose fits: a red sedan at two azimuths and a white SUV."""
    out = []
    for model, az, albedo in (
        ("sedan", 35.0, (0.6, 0.08, 0.07)),
        ("sedan", 300.0, (0.6, 0.08, 0.07)),
        ("suv", 60.0, (0.8, 0.8, 0.8)),
    ):
        shot = render_shot(model=model, azimuth=az, albedo=albedo, size=(320, 240))
        out.append(fit_image(shot.image, "visible", model=shot.model, pose=json.loads(shot.pose_json)))
    return out


# --------------------------------------------------------------------------- smoke


def test_smoke_pair_cues_name_every_cue(fits):
    c = pair_cues(fits[0], fits[1], nmd=0.03)
    assert set(c) == set(CUES)
    assert c["nmd"] == {"value": pytest.approx(0.03), "reliability": pytest.approx(1.0)}
    assert c["colour"]["value"] == pytest.approx(colour_distance(paint_of(fits[0]), paint_of(fits[1]), CUE_KL))


def test_smoke_pair_cues_match_the_fits_when_no_nmd_is_given(fits):
    from engine.matching.match import match_fits

    c = pair_cues(fits[0], fits[1])
    assert c["nmd"]["value"] == pytest.approx(match_fits(fits[0], fits[1]).nmd)


# --------------------------------------------------------------------------- exception


def test_exception_failed_fit_misses_every_cue(fits):
    m = cue_matrices([None, fits[0]], [fits[1]], np.array([[np.nan], [0.05]]))
    for name in CUES:
        assert math.isnan(m.values[name][0, 0]) and m.reliability[name][0, 0] == 0.0
    assert fit_evidence(None) is MISSING


def test_exception_nmd_matrix_of_the_wrong_shape(fits):
    with pytest.raises(ValueError, match="expected"):
        cue_matrices(fits, fits, np.zeros((2, 3)))


def test_exception_paints_of_two_spectra_are_not_compared():
    vis = FitEvidence(1.0, np.array([50.0, 0, 0]), 1.0, None, 0.0, channels=3)
    nir = FitEvidence(1.0, np.array([50.0, 0, 0]), 1.0, None, 0.0, channels=1)
    m = evidence_matrices([vis], [vis, nir])
    assert m.values["colour"][0, 0] == pytest.approx(0.0)
    assert math.isnan(m.values["colour"][0, 1]) and m.reliability["colour"][0, 1] == 0.0


# --------------------------------------------------------------------------- cardinality


def test_cardinality_matrix_shapes_and_reliability_range(fits):
    D = np.full((2, 3), 0.05)
    m = cue_matrices(fits[:2], fits, D)
    assert m.shape == (2, 3)
    for name in CUES:
        assert m.values[name].shape == m.reliability[name].shape == (2, 3)
        r = m.reliability[name]
        assert np.all((r >= 0) & (r <= 1))
    assert set(m.rows([1]).values) == set(CUES) and m.rows([1]).shape == (1, 3)
    assert "nmd" not in cue_matrices(fits, fits).values  # no NMD given: the cue is left out


# --------------------------------------------------------------------------- feature


def test_feature_matrix_equals_pairs_one_by_one(fits):
    D = np.arange(9, dtype=float).reshape(3, 3) / 100 + 0.01
    m = cue_matrices(fits, fits, D)
    for i, p in enumerate(fits):
        for j, e in enumerate(fits):
            assert m.values["nmd"][i, j] == pytest.approx(D[i, j])
            assert m.values["colour"][i, j] == pytest.approx(
                colour_distance(paint_of(p), paint_of(e), CUE_KL), abs=1e-9
            )
            for name, want in (
                ("shape", shape_distance(shape_of(p), shape_of(e))),
                ("detail", detail_distance(detail_of(p), detail_of(e))),
            ):
                got = m.values[name][i, j]
                assert (math.isnan(want) and math.isnan(got)) or got == pytest.approx(want), name
    assert m.values["colour"][0, 2] > m.values["colour"][0, 1]  # red vs white beyond red vs red


def test_feature_evidence_is_memoised_and_follows_confidence(fits):
    from dataclasses import replace

    ev = fit_evidence(fits[0])
    assert fit_evidence(fits[0]) is ev
    doubtful = replace(fits[0], confidence=0.3, _cache={})
    m = cue_matrices([doubtful], [fits[1]], np.array([[0.05]]))
    assert m.reliability["nmd"][0, 0] == pytest.approx(0.3)
