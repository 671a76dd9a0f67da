"""The evidence model (engine.evidence.fusion) and its fitting (engine.evidence.fitting):
record round trip and bad records, monotone LLRs, a missing cue adding nothing, the
docstring's worked number, and two weak cues fused beating each alone on pairs the model
was not fitted on."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.evaluation.decision_metrics import verification_rates
from engine.evidence.cues import CueMatrices
from engine.evidence.fitting import _balanced_weights, fit_evidence_model
from engine.evidence.fusion import (
    FORMAT,
    CueModel,
    EvidenceModel,
    default_evidence,
    load_evidence,
    loads_evidence,
    parse_evidence,
)


def _model() -> EvidenceModel:
    return EvidenceModel(
        "visible",
        {"nmd": CueModel(-6.0, -3.0), "colour": CueModel(4.0, -1.5, transform="log1p")},
        source={"data": "hand", "pairs": {"same": 1, "different": 1}},
        created_at="2026-12-24T00:00:00Z",
    )


def _one(**cues) -> CueMatrices:
    return CueMatrices(
        {k: np.array([[np.nan if v is None else v[0]]]) for k, v in cues.items()},
        {k: np.array([[1.0 if v is None else v[1]]]) for k, v in cues.items()},
    )


# --------------------------------------------------------------------------- smoke


def test_smoke_record_round_trip(tmp_path):
    m = _model()
    back = parse_evidence(m.to_json(), "visible")
    assert back == m and back.to_json() == m.to_json()
    assert back.to_json()["format"] == FORMAT == "vmatch-evidence-1"
    path = tmp_path / "ev.json"
    path.write_text(m.dumps())
    assert load_evidence(path).to_json() == m.to_json()
    assert loads_evidence(m.dumps()).cues["colour"].transform == "log1p"


@pytest.mark.parametrize("spectrum", ["visible", "nir"])
def test_smoke_packaged_defaults_load_and_name_their_data(spectrum):
    m = default_evidence(spectrum)
    assert m.spectrum == spectrum and m.cues
    assert m.source.get("data") and m.source["pairs"]["same"] > 0
    assert EvidenceModel.load_default(spectrum) is m


def test_smoke_docstring_worked_number():
    m = _model()
    cues = _one(nmd=(math.exp(-3.0), 0.8), colour=(30.0, 1.0))
    llr = m.llrs(cues)
    assert llr["nmd"][0, 0] == pytest.approx(0.8 * 6 * math.tanh(0.5), abs=1e-6)
    assert llr["nmd"][0, 0] == pytest.approx(2.22, abs=5e-3)
    assert llr["colour"][0, 0] == pytest.approx(-1.14, abs=5e-3)
    assert float(m.p_same(cues)[0, 0]) == pytest.approx(0.747, abs=2e-3)
    assert m.decide(m.p_same(cues))[0, 0] == "unsure"
    alone = m.only(["nmd"])
    assert float(alone.p_same(_one(nmd=(math.exp(-3.0), 0.8)))[0, 0]) == pytest.approx(0.902, abs=2e-3)


# --------------------------------------------------------------------------- exception


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda o: o.update(format="vmatch-calibration-1"), "format"),
        (lambda o: o.update(spectrum="uv"), "spectrum"),
        (lambda o: o.update(cues={}), "cues"),
        (lambda o: o["cues"].update(texture={"a": 1, "b": -1}), "unknown cue"),
        (lambda o: o["cues"]["nmd"].update(b=0.5), "'b' must be <= 0"),
        (lambda o: o["cues"]["nmd"].update(a="x"), "'a' must be a finite number"),
        (lambda o: o["cues"]["nmd"].update(gamma=-1), "'gamma'"),
        (lambda o: o["cues"]["nmd"].update(transform="sqrt"), "transform"),
        (lambda o: o["cues"].update(nmd=[1, 2]), "must be an object"),
        (lambda o: o.update(thresholds={"same": 0.2, "different": 0.5}), "must lie below"),
        (lambda o: o.update(thresholds=[0.9]), "thresholds"),
        (lambda o: o.update(prior=1.0), "'prior'"),
    ],
)
def test_exception_bad_records_say_what_is_wrong(edit, words):
    obj = json.loads(_model().dumps())
    edit(obj)
    with pytest.raises(InputError, match=words):
        parse_evidence(obj)


def test_exception_other_spectrum_bad_json_and_missing_file(tmp_path):
    with pytest.raises(InputError, match="made for visible images, not nir"):
        parse_evidence(_model().to_json(), "nir")
    with pytest.raises(InputError, match="not valid JSON"):
        loads_evidence(b"{nope")
    with pytest.raises(InputError, match="must be a JSON object"):
        parse_evidence([1, 2])
    with pytest.raises(InputError, match="not found"):
        load_evidence(tmp_path / "absent.json")
    with pytest.raises(InputError, match="spectrum must be"):
        default_evidence("uv")
    with pytest.raises(InputError, match="none of the cues"):
        _model().only(["shape"])


def test_exception_fitting_needs_both_kinds_of_pair():
    cues = CueMatrices({"nmd": np.array([0.1, 0.2, 0.3])}, {"nmd": np.ones(3)})
    with pytest.raises(InputError, match="comparable same-vehicle and different-vehicle"):
        fit_evidence_model(cues, [True, True, True], "visible")


# --------------------------------------------------------------------------- cardinality


def test_cardinality_matrices_keep_their_shape_and_a_missing_cue_matrix_counts_zero():
    m = _model()
    cues = CueMatrices({"nmd": np.full((3, 4), 0.1)}, {"nmd": np.ones((3, 4))})
    llr = m.llrs(cues)
    assert llr["nmd"].shape == llr["colour"].shape == (3, 4)
    assert np.all(llr["colour"] == 0)
    assert m.p_same(cues).shape == (3, 4)


def test_cardinality_balanced_weights_worked_number():
    w = _balanced_weights(np.r_[np.ones(80, bool), np.zeros(700, bool)])
    assert w[0] == pytest.approx(4.875) and w[-1] == pytest.approx(780 / 1400)
    assert w[:80].sum() == pytest.approx(w[80:].sum())


# --------------------------------------------------------------------------- feature


def test_feature_llr_strictly_monotone_and_bounded():
    for cue in _model().cues.values():
        x = np.geomspace(1e-3, 1e3, 400)
        llr = cue.llr(x)
        assert np.all(np.diff(llr) < 0)  # the soft clip keeps the order: no ties among small distances
        assert llr.max() < cue.clip and llr.min() > -cue.clip


def test_feature_max_same_bounds_agreement_only():
    cue = CueModel(4.0, -1.5, transform="log1p", max_same=1.2)
    near, far = cue.shrunk(np.array([0.0, 0.5])), cue.shrunk(np.array([400.0]))
    assert np.all(near < 1.2) and near[0] > near[1] > 0  # agreement: weak, still ordered
    assert far[0] < -3.0  # disagreement keeps its strength
    assert cue.llr(np.array([0.0]))[0] > 1.2  # the cue's own LLR is not bounded: what it adds is


def test_feature_max_same_bound_holds_after_the_weight():
    # The docstring's worked number: ΔE 2, weight 1.3, bound 1.2 -> adds 1.18, never above 1.2.
    cue = CueModel(4.0, -1.5, weight=1.3, transform="log1p", max_same=1.2)
    assert cue.shrunk(np.array([2.0]))[0] == pytest.approx(
        1.2 * math.tanh(1.3 * 6 * math.tanh(2.352 / 6) / 1.2), abs=2e-3
    )
    assert cue.shrunk(np.geomspace(1e-3, 1e3, 200)).max() < 1.2
    heavy = CueModel(4.0, -1.5, weight=2.0, transform="log1p", max_same=1.2)
    assert heavy.shrunk(np.array([400.0]))[0] == pytest.approx(2.0 * cue.llr(np.array([400.0]))[0])
    back = parse_evidence(EvidenceModel("visible", {"colour": cue}).to_json())
    assert back.cues["colour"].max_same == 1.2


def test_feature_fitted_class_cues_are_bounded_for_same():
    from engine.evidence.fitting import CLASS_SHARE

    cues, y = _pairs(np.random.default_rng(4), 100, 300)
    m = fit_evidence_model(cues, y, "visible")
    assert m.cues["colour"].max_same == pytest.approx(-math.log(CLASS_SHARE["colour"]), abs=1e-4)
    assert m.cues["nmd"].max_same is None


def test_feature_missing_or_unreliable_cue_adds_nothing():
    m = _model()
    base = float(m.p_same(_one(nmd=(0.05, 1.0)))[0, 0])
    assert float(m.p_same(_one(nmd=(0.05, 1.0), colour=None))[0, 0]) == pytest.approx(base)
    assert float(m.p_same(_one(nmd=(0.05, 1.0), colour=(80.0, 0.0)))[0, 0]) == pytest.approx(base)
    ans = m.answer({"nmd": {"value": None}, "colour": {"value": None}})
    assert ans["p_same"] == pytest.approx(m.prior) and ans["decision"] == "unsure"
    assert all(c["llr"] == 0 for c in ans["cues"].values())
    half = m.answer({"nmd": {"value": 0.01, "reliability": 0.5}})["cues"]["nmd"]["llr"]
    full = m.answer({"nmd": {"value": 0.01, "reliability": 1.0}})["cues"]["nmd"]["llr"]
    assert 0 < half < full  # shrunk toward 0 by the reliability


def _pairs(rng, n_same, n_diff, shift=1.0):
    """Two independent weak cues: same pairs have log-distances ``shift`` lower (d' = 1)."""
    y = np.r_[np.ones(n_same, bool), np.zeros(n_diff, bool)]
    vals = {c: np.exp(rng.normal(0.0, 1.0, len(y)) - shift * y) for c in ("nmd", "colour")}
    return CueMatrices(vals, {c: np.ones(len(y)) for c in vals}), y


def test_feature_two_weak_cues_fused_beat_each_alone():
    train, y = _pairs(np.random.default_rng(1), 150, 600)
    test, yt = _pairs(np.random.default_rng(2), 150, 600)
    m = fit_evidence_model(train, y, "visible", {"data": "synthetic"})
    assert all(c.b < 0 for c in m.cues.values())
    eer = {name: verification_rates(-m.only([name]).log_odds(test), yt)["eer"] for name in ("nmd", "colour")}
    fused = verification_rates(-m.log_odds(test), yt)["eer"]
    assert fused < min(eer.values()) - 0.03, (fused, eer)
    assert m.source["pairs"] == {"same": 150, "different": 600} and m.source["data"] == "synthetic"


def test_feature_fitted_weights_fall_for_a_duplicated_cue():
    rng = np.random.default_rng(3)
    cues, y = _pairs(rng, 200, 600)
    dup = CueMatrices(
        {"nmd": cues.values["nmd"], "colour": cues.values["nmd"].copy()},
        {"nmd": np.ones(len(y)), "colour": np.ones(len(y))},
    )
    indep = fit_evidence_model(cues, y, "visible")
    same = fit_evidence_model(dup, y, "visible")
    assert sum(c.weight for c in same.cues.values()) < sum(c.weight for c in indep.cues.values())


def test_feature_a_cue_that_repeats_the_paint_says_nothing_once_the_paint_agrees():
    # Two paint classes; 30 % of the different-vehicle pairs share a paint. The NMD here only
    # knows whether the paints agree (no identity beyond it): fitted on the pairs whose paint
    # agrees it must learn ~nothing, so two cars of one paint are never called "same".
    rng = np.random.default_rng(5)
    n_same, n_diff = 200, 800
    y = np.r_[np.ones(n_same, bool), np.zeros(n_diff, bool)]
    one_paint = y | (rng.random(len(y)) < 0.3)
    colour = np.where(one_paint, rng.uniform(0.5, 4.0, len(y)), rng.uniform(20.0, 60.0, len(y)))
    nmd = np.exp(np.where(one_paint, -2.5, -0.5) + 0.3 * rng.normal(size=len(y)))
    cues = CueMatrices({"colour": colour, "nmd": nmd}, {"colour": np.ones(len(y)), "nmd": np.ones(len(y))})
    m = fit_evidence_model(cues, y, "visible")
    assert m.cues["nmd"].extra["given"] == "colour agrees"
    assert abs(m.cues["nmd"].b) < 0.5  # nearly flat: nothing beyond the paint
    twins = one_paint & ~y
    p = m.p_same(cues)
    assert np.all(m.decide(p[twins]) != "same")
    assert np.median(p[y]) > np.median(p[~one_paint])  # the paint still separates
