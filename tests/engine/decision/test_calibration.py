"""Calibration: NMD and fit confidences -> p_same and same / different / unsure; reading,
checking and fitting calibration records."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.decision.calibration import (
    Calibration,
    MethodCalibration,
    default_calibration,
    fit_method_calibration,
    load_calibration,
    loads_calibration,
    parse_calibration,
)
from engine.evaluation.decision_metrics import expected_calibration_error

WORKED = MethodCalibration(-8.0, -4.0, 1.0, 0.5)


def _record(**over) -> dict:
    rec = Calibration("visible", {"full": WORKED}, 0.9, 0.1, "2026-01-01T00:00:00Z", {"data": "test"}).to_json()
    rec.update(over)
    return rec


def _draw(model: MethodCalibration, n: int, seed: int):
    """Pairs drawn from the model itself: log-NMD per class, confidences, labels by p_same."""
    rng = np.random.default_rng(seed)
    nmd = np.exp(rng.uniform(np.log(0.02), np.log(0.6), n))
    c1, c2 = rng.uniform(0.3, 1.0, n), rng.uniform(0.3, 1.0, n)
    same = rng.random(n) < model.p_same(nmd, c1, c2)
    return nmd, c1, c2, same


# --------------------------------------------------------------------------- smoke


def test_answer_has_a_probability_and_a_decision():
    cal = parse_calibration(_record())
    a = cal.answer(0.05, 0.99, 0.99, "full")
    assert set(a) == {"p_same", "decision"} and 0 <= a["p_same"] <= 1
    assert a["decision"] in ("same", "different", "unsure")
    assert cal.summary()["spectrum"] == "visible" and cal.summary()["data"] == "test"


def test_packaged_defaults_cover_both_spectra_and_every_method():
    for spectrum in ("visible", "nir"):
        cal = default_calibration(spectrum)
        assert cal.spectrum == spectrum
        assert set(cal.methods) == {"full", "uniform_albedo", "average_texture", "no_illumination"}
        assert cal.source.get("data") and cal.source.get("pairs") and cal.created_at
        for m in cal.methods.values():
            assert m.b < 0  # a larger NMD is never likelier the same vehicle


# --------------------------------------------------------------------------- feature


def test_worked_numbers_of_the_docstring():
    p = WORKED.p_same([np.exp(-2.0), np.exp(-3.0), np.exp(-3.0)], [1.0, 0.9, 1.0], [1.0, 0.8, None])
    assert p == pytest.approx([0.5, 0.847, 0.982], abs=1e-3)
    cal = Calibration("visible", {"full": WORKED})
    assert list(cal.decide(p)) == ["unsure", "unsure", "same"]


def test_uncertain_fits_lean_to_unsure_whatever_the_nmd():
    cal = Calibration("visible", {"full": WORKED})
    for nmd in (0.01, 0.05, 0.5, 1.2):
        sure = cal.answer(nmd, 1.0, 1.0)
        doubtful = cal.answer(nmd, 0.3, 0.4)
        assert abs(doubtful["p_same"] - 0.5) < abs(sure["p_same"] - 0.5)
        assert doubtful["decision"] == "unsure"
    assert cal.answer(0.01, 1.0, 1.0)["decision"] == "same"
    assert cal.answer(1.2, 1.0, 1.0)["decision"] == "different"


def test_nothing_comparable_is_the_prior_and_unsure():
    cal = Calibration("visible", {"full": WORKED})
    for nmd in (None, float("inf"), float("nan")):
        assert cal.answer(nmd, 1.0, 1.0) == {"p_same": 0.5, "decision": "unsure"}


def test_p_same_falls_as_nmd_rises():
    nmd = np.geomspace(0.005, 1.4, 40)
    p = WORKED.p_same(nmd, 0.9, 0.95)
    assert np.all(np.diff(p) < 0)


def test_fit_recovers_a_model_it_was_drawn_from_and_is_calibrated_on_fresh_pairs():
    truth = MethodCalibration(-9.0, -4.5, 1.5, 0.5)
    got = fit_method_calibration(*_draw(truth, 3000, seed=1), prior=0.5)
    assert got.b == pytest.approx(truth.b, rel=0.35)  # steep slopes are weakly identified
    assert got.nmd_at_half == pytest.approx(truth.nmd_at_half, rel=0.15)
    assert 1.0 <= got.gamma <= 3.0
    nmd, c1, c2, same = _draw(truth, 3000, seed=2)
    assert expected_calibration_error(got.p_same(nmd, c1, c2), same) < 0.04


def test_record_round_trips(tmp_path):
    cal = parse_calibration(_record())
    path = tmp_path / "cal.json"
    path.write_text(cal.dumps())
    back = load_calibration(path, "visible")
    assert back.to_json() == cal.to_json()
    assert back.answer(0.07, 0.9, 0.9) == cal.answer(0.07, 0.9, 0.9)


# --------------------------------------------------------------------------- exception


@pytest.mark.parametrize(
    "bad, words",
    [
        ([1, 2], "JSON object"),
        ({"spectrum": "uv", "methods": {"full": {"a": 0, "b": -1}}}, "spectrum"),
        ({"spectrum": "visible"}, "methods"),
        ({"spectrum": "visible", "methods": {"full": {"a": "x", "b": -1}}}, "'a'"),
        ({"spectrum": "visible", "methods": {"full": {"a": 0, "b": 2}}}, "'b' must be <= 0"),
        ({"spectrum": "visible", "methods": {"full": {"a": 0, "b": -1, "gamma": float("nan")}}}, "gamma"),
        (
            {
                "spectrum": "visible",
                "methods": {"full": {"a": 0, "b": -1}},
                "thresholds": {"same": 0.2, "different": 0.8},
            },
            "below",
        ),
        ({"format": "other-2", "spectrum": "visible", "methods": {"full": {"a": 0, "b": -1}}}, "format"),
    ],
)
def test_malformed_records_are_refused_with_a_sentence(bad, words):
    with pytest.raises(InputError, match=words):
        parse_calibration(bad)


def test_a_record_for_the_other_spectrum_is_refused(tmp_path):
    path = tmp_path / "nir.json"
    path.write_text(json.dumps(_record(spectrum="nir")))
    with pytest.raises(InputError, match="made for nir images, not visible"):
        load_calibration(path, "visible")
    assert load_calibration(path, "nir").spectrum == "nir"


def test_missing_and_unreadable_files_are_refused(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_calibration(tmp_path / "nope.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_calibration(tmp_path / "bad.json")
    with pytest.raises(InputError, match="not valid JSON"):
        loads_calibration(b"\xff\xfe")


def test_an_unknown_method_is_refused_by_name():
    cal = parse_calibration(_record())
    with pytest.raises(InputError, match="no model for method 'sideways'"):
        cal.answer(0.1, 1, 1, "sideways")


def test_fitting_needs_both_kinds_of_pairs():
    with pytest.raises(InputError, match="same-vehicle and different-vehicle"):
        fit_method_calibration([0.1, 0.2, 0.3, 0.4, 0.5], [1] * 5, [1] * 5, [True] * 5)
