"""The verification protocol: pair sampling, pair distances, the whole run on a tiny set."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.decision.calibration import Calibration, MethodCalibration
from engine.evaluation import verification_eval as ver

LABELS = np.repeat(np.arange(8), 5)  # 8 vehicles x 5 images (the module docstring's worked number)


# --------------------------------------------------------------------------- smoke


def test_pairs_of_the_worked_number():
    p = ver.sample_pairs(LABELS)
    assert p.counts == {"same": 80, "different": 80}
    assert np.all(p.ref < p.tgt)


@pytest.mark.slow
def test_run_on_a_tiny_set(tiny_set, tmp_path):
    out = ver.run_verification(tiny_set, cache_dir=tmp_path / "cache", out_dir=tmp_path / "rep")
    assert out["pairs"] == {"same": 2, "different": 2}
    assert set(out["methods"]) == {"full", "uniform_albedo", "average_texture", "no_illumination"}
    for v in out["methods"].values():
        assert {"auc", "eer", "tar_at_far", "ece", "decision_error", "unsure_fraction"} <= set(v)
        assert 0 <= v["auc"] <= 1 and 0 <= v["unsure_fraction"] <= 1
    assert out["calibration"]["in_force"] == "default" and out["boxes"] == "given"
    for f in ("index.html", "results.json", "table.md", "roc.png", "reliability.png", "nmd_hist.png"):
        assert (tmp_path / "rep" / f).is_file(), f
    res = json.loads((tmp_path / "rep" / "results.json").read_text())
    assert len(res["pair_list"]) == 4 and "made_calibration" not in res
    cal = out["made_calibration"]
    assert cal is None or (cal.spectrum == "visible" and cal.source["pairs"] == out["pairs"])
    again = ver.run_verification(tiny_set, cache_dir=tmp_path / "cache")
    assert again["timings_s"]["fits_cached"] == 4  # each image fitted once, then cached


# --------------------------------------------------------------------------- feature


def test_different_pairs_are_seeded_distinct_and_of_two_vehicles():
    a, b, c = ver.sample_pairs(LABELS, 0), ver.sample_pairs(LABELS, 0), ver.sample_pairs(LABELS, 1)
    assert np.array_equal(a.ref, b.ref) and np.array_equal(a.tgt, b.tgt)
    assert not (np.array_equal(a.ref, c.ref) and np.array_equal(a.tgt, c.tgt))
    d = ~a.same
    assert np.all(LABELS[a.ref[d]] != LABELS[a.tgt[d]]) and np.all(LABELS[a.ref[~d]] == LABELS[a.tgt[~d]])
    assert len({(int(i), int(j)) for i, j in zip(a.ref, a.tgt)}) == len(a.ref)


def test_few_different_pairs_are_all_taken():
    p = ver.sample_pairs(np.array([0, 0, 0, 0, 1]))  # 6 same pairs, 4 different ones
    assert p.counts == {"same": 6, "different": 4}


def test_pair_distances_read_the_matrix_as_target_row_reference_column():
    D = np.arange(16.0).reshape(4, 4)
    pairs = ver.PairSet(np.array([0, 1]), np.array([2, 3]), np.array([True, False]))
    assert ver.pair_distances([None] * 4, pairs, "full", D).tolist() == [8.0, 13.0]


def test_metrics_use_the_calibration_given():
    nmd = np.array([0.02, 0.03, 0.5, 0.6])
    same = np.array([True, True, False, False])
    sharp = Calibration("visible", {"full": MethodCalibration(-8.0, -4.0)})
    m, p = ver.method_metrics(nmd, np.ones(4), np.ones(4), same, sharp, "full")
    assert m["auc"] == 1.0 and m["decision_error"] == 0.0 and m["unsure_fraction"] == 0.0 and p[0] > 0.9
    m2, _ = ver.method_metrics(nmd, np.full(4, 0.3), np.full(4, 0.3), same, sharp, "full")
    assert m2["unsure_fraction"] == 1.0 and m2["decision_error"] == 0.0  # doubtful fits: unsure
    none, p0 = ver.method_metrics(nmd, np.ones(4), np.ones(4), same, None, "full")
    assert none["ece"] is None and p0 is None and none["auc"] == 1.0


# --------------------------------------------------------------------------- exception


def test_a_calibration_of_the_other_spectrum_is_refused(tiny_set, tmp_path):
    nir = Calibration("nir", {"full": MethodCalibration(-8.0, -4.0)})
    with pytest.raises(InputError, match="made for nir images"):
        ver.run_verification(tiny_set, cache_dir=tmp_path / "cache", calibration=nir)


def test_unknown_methods_are_refused(tiny_set):
    with pytest.raises(InputError, match="unknown method"):
        ver.run_verification(tiny_set, methods=["sideways"])


def test_open_set_rates_on_a_hand_made_matrix():
    # Vehicles 0, 1 enrolled (two images each), vehicle 2 (images 4, 5) not enrolled.
    labels = np.array([0, 0, 1, 1, 2, 2])
    D = np.full((6, 6), 0.9)
    for a, b in ((0, 1), (2, 3), (4, 5)):
        D[a, b] = D[b, a] = 0.02  # each vehicle's own images look alike
    D[4, 0] = 0.135  # probe 4 is fairly close to vehicle 0 (p_same 0.5): unsure, still "not enrolled"
    np.fill_diagonal(D, np.nan)
    cal = Calibration("visible", {"full": MethodCalibration(-8.0, -4.0)})
    r = ver.open_set_rates(D, labels, np.ones(6), cal, "full", [0, 1])
    assert r["probes"] == {"enrolled": 4, "not_enrolled": 2}
    assert r["not_enrolled_answered_not_enrolled"] == 1.0 and r["not_enrolled_called_different"] == 0.5
    assert r["enrolled_answered_not_enrolled"] == 0.0 and r["enrolled_wrong_gallery_same"] == 0.0
    doubtful = ver.open_set_rates(D, labels, np.full(6, 0.3), cal, "full", [0, 1])
    assert doubtful["enrolled_answered_not_enrolled"] == 1.0  # uncertain fits: never a confident "enrolled"
