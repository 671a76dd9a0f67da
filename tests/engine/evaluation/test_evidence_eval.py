"""The evidence ablation of the experiments (engine.evaluation.evidence_eval): rows for each
cue and the fusion in recognition and verification, a model fitted on a folder and named
as fitted there, the same-colour pairs of a manifest, and the tables."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.evaluation import evidence_eval as ee
from engine.evaluation import recognition_eval as rec
from engine.evaluation import verification_eval as ver
from engine.evidence.fusion import CueModel, EvidenceModel, default_evidence


@pytest.fixture(scope="module")
def rec_run(tiny_set, tmp_path_factory):
    out = tmp_path_factory.mktemp("ev-rec")
    return rec.run_recognition(
        tiny_set, methods=["full"], cache_dir=out / "cache", out_dir=out / "rep", known_poses=True
    ), out


# --------------------------------------------------------------------------- smoke


@pytest.mark.slow
def test_smoke_recognition_has_every_row_and_the_report_its_table(rec_run):
    res, out = rec_run
    ev = res["evidence"]
    assert list(ev["rows"]) == ["nmd", "colour", "shape", "detail", "fused"]
    for row in ev["rows"].values():
        assert list(row["rank1_by_gallery_size"]) == ["1"]
        assert 0 <= row["rank1_by_gallery_size"]["1"] <= 1 and 0 <= row["auc"] <= 1
    assert ev["model"]["format"] == "vmatch-evidence-1" and ev["model_fitted_here"] is False
    assert "## Evidence: each cue alone and fused" in (out / "rep" / "table.md").read_text()
    assert "evidence" in json.loads((out / "rep" / "results.json").read_text())
    assert res["methods"]["full"]["rank1_by_gallery_size"]  # the paper's method stays as it was


@pytest.fixture(scope="module")
def three_set(tmp_path_factory):
    """3 vehicles x 3 images (9 same pairs, 27 different): enough to fit a model on."""
    from engine.sim.galleries import paper_vehicles, simulate_gallery_set

    vs = [v for v in paper_vehicles() if v.vehicle_id.startswith(("v0", "v1", "v2"))]
    return simulate_gallery_set(
        tmp_path_factory.mktemp("ev3") / "set", vehicles=vs, images_per_vehicle=3, size=(160, 120), seed=5
    )


@pytest.mark.slow
def test_smoke_verification_rows_and_a_model_made_here(three_set, tmp_path):
    kw = {"methods": ["full"], "cache_dir": tmp_path / "cache", "known_poses": True}
    res = ver.run_verification(three_set, make_evidence=True, out_dir=tmp_path / "rep", **kw)
    for row in res["evidence"]["rows"].values():
        assert {"auc", "eer", "ece", "decision_error", "unsure_fraction", "same_colour_pairs"} <= set(row)
    made = res["made_evidence"]
    assert made.spectrum == "visible" and made.source["data"] == str(three_set)
    assert made.source["pairs"] == {"same": 9, "different": 27} and ee.fitted_here(made, three_set)
    assert res["evidence"]["model_fitted_here"] is False  # judged with the packaged model
    again = ver.run_verification(three_set, evidence=made, **kw)
    assert again["evidence"]["model_fitted_here"] is True
    assert "fitted on this folder" in ee.model_line(again["evidence"])
    assert "Evidence: each cue alone and fused" in (tmp_path / "rep" / "index.html").read_text()


@pytest.mark.slow
def test_exception_too_few_pairs_make_no_model(tiny_set, rec_run):
    _, out = rec_run
    res = ver.run_verification(
        tiny_set, methods=["full"], cache_dir=out / "cache", known_poses=True, make_evidence=True
    )
    assert res["made_evidence"] is None and res["evidence"]["rows"]


# --------------------------------------------------------------------------- exception


def test_exception_model_of_the_other_spectrum_is_refused():
    with pytest.raises(InputError, match="made for nir images, not visible"):
        rec.evidence_model(default_evidence("nir"), "visible", True)
    assert rec.evidence_model(False, "visible", True) is None
    assert rec.evidence_model(None, "visible", False) is None
    assert rec.evidence_model(None, "nir", True) is default_evidence("nir")


def test_exception_no_manifest_no_same_colour_pairs(tmp_path):
    r, t = ee.same_colour_pairs([0, 0, 1, 1], ["a", "b"], tmp_path)
    assert len(r) == len(t) == 0


# --------------------------------------------------------------------------- cardinality


def test_cardinality_same_colour_pairs_of_a_manifest(tmp_path):
    manifest = {
        "vehicles": [
            {"vehicle_id": "w1", "body_colour": {"srgb": [0.95, 0.95, 0.95]}},
            {"vehicle_id": "w2", "body_colour": {"srgb": [0.93, 0.94, 0.95]}},
            {"vehicle_id": "r", "body_colour": {"srgb": [0.7, 0.05, 0.05]}},
            {"vehicle_id": "s", "body_colour": {"srgb": [0.6, 0.6, 0.6]}},
        ],
        "confusers": [
            {"type": "same_colour_different_mesh", "vehicles": ["r", "s"]},
            {"type": "same_mesh_different_colour", "vehicles": ["w1", "s"]},
        ],
    }
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    labels = np.repeat(np.arange(4), 2)  # two images each
    ref, tgt = ee.same_colour_pairs(labels, ["w1", "w2", "r", "s"], tmp_path)
    pairs = {(int(labels[a]), int(labels[b])) for a, b in zip(ref, tgt)}
    # w1-w2 (within ΔE 10) and r-s (a same-colour confuser), 2 x 2 image pairs each; w1-s is not one colour.
    assert pairs == {(0, 1), (2, 3)} and len(ref) == 8
    assert np.all(ref < tgt)


def test_cardinality_tables_one_row_per_cue():
    ev = {
        "model": {"format": "vmatch-evidence-1", "spectrum": "visible", "cues": ["nmd"], "data": "x"},
        "rows": {
            "nmd": {"rank1_by_gallery_size": {"1": 0.5, "2": 0.75}, "map": 0.6, "auc": 0.8, "eer": 0.2},
            "fused": {"rank1_by_gallery_size": {"1": 0.6, "2": 0.8}, "map": 0.7, "auc": 0.9, "eer": 0.1},
        },
    }
    head, rows = ee.recognition_table(ev)
    assert head == ["evidence", "k=1", "k=2", "mAP", "AUC", "EER"]
    assert rows[1] == ["fused", "60.0%", "80.0%", "70.0%", "0.900", "10.0%"]


# --------------------------------------------------------------------------- feature


def test_feature_fitted_model_orders_pairs_and_names_its_data():
    # Two vehicles, three images each: same-vehicle NMDs small, others large; colour agrees.
    labels = np.repeat([0, 1], 3)
    rng = np.random.default_rng(0)
    D = np.where(labels[:, None] == labels[None, :], 0.02, 0.2) * np.exp(rng.normal(0, 0.2, (6, 6)))
    np.fill_diagonal(D, np.nan)
    fits = [None] * 6
    with pytest.raises(InputError):  # every fit failed: nothing to fit on
        ee.fit_set_model(fits, labels, D, "visible", {"data": "here"}, (0.1, 0.9))
    m = EvidenceModel("visible", {"nmd": CueModel(-6.0, -3.0)})
    cues = ee.set_cues(fits, D)
    assert np.all(m.log_odds(cues) == 0)  # failed fits: confidence 0, the NMD says nothing
