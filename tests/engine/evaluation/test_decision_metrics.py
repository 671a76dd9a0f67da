"""ROC, AUC, EER, TAR at FAR, ECE, decision rates and FastReID mAP against hand-worked numbers."""

from __future__ import annotations

import numpy as np
import pytest

from engine.evaluation import decision_metrics as dm

NAN, INF = np.nan, np.inf


# --------------------------------------------------------------------------- smoke


def test_verification_rates_shape():
    r = dm.verification_rates([0.1, 0.3, 0.2, 0.4], [1, 1, 0, 0])
    assert set(r) == {"auc", "eer", "tar_at_far", "far_resolution"}
    assert set(r["tar_at_far"]) == {"0.01", "0.001"} and r["far_resolution"] == 0.5


# --------------------------------------------------------------------------- feature


def test_worked_roc_of_the_docstring():
    roc = dm.roc_curve([0.1, 0.3, 0.2, 0.4], [True, True, False, False])
    assert roc.far.tolist() == [0, 0, 0.5, 0.5, 1] and roc.tar.tolist() == [0, 0.5, 0.5, 1, 1]
    assert dm.auc(roc) == pytest.approx(0.75)
    assert dm.eer(roc) == pytest.approx(0.5)
    assert dm.tar_at_far(roc, 0.01) == 0.5


def test_auc_is_the_mann_whitney_statistic_with_ties_half():
    rng = np.random.default_rng(3)
    same = rng.integers(0, 4, 60) / 4.0
    diff = rng.integers(1, 6, 70) / 4.0
    d = np.r_[same, diff]
    y = np.r_[np.ones(60, bool), np.zeros(70, bool)]
    wins = (same[:, None] < diff[None, :]).mean() + 0.5 * (same[:, None] == diff[None, :]).mean()
    assert dm.auc(dm.roc_curve(d, y)) == pytest.approx(wins)


def test_perfect_and_reversed_separation():
    y = [1, 1, 1, 0, 0, 0]
    good = dm.roc_curve([0.1, 0.2, 0.3, 0.5, 0.6, 0.7], y)
    assert dm.auc(good) == 1.0 and dm.eer(good) == 0.0 and dm.tar_at_far(good, 0.001) == 1.0
    bad = dm.roc_curve([0.5, 0.6, 0.7, 0.1, 0.2, 0.3], y)
    assert dm.auc(bad) == 0.0 and dm.eer(bad) == 1.0 and dm.tar_at_far(bad, 0.01) == 0.0


def test_failed_comparisons_are_the_largest_distance():
    roc = dm.roc_curve([0.1, NAN, INF, 0.5], [1, 1, 0, 0])
    # The same pair with NaN ties the different pair with inf: accepted together, last.
    assert roc.far.tolist() == [0, 0, 0.5, 1] and roc.tar.tolist() == [0, 0.5, 0.5, 1]
    # Mann-Whitney: (0.1 < inf) + (0.1 < 0.5) + tie (inf, inf) / 2 + (inf > 0.5) 0, over 4 pairs.
    assert dm.auc(roc) == pytest.approx(2.5 / 4)


def test_ece_worked_number_and_a_calibrated_sample():
    assert dm.expected_calibration_error([0.9, 0.9, 0.1, 0.1], [1, 0, 0, 0]) == pytest.approx(0.25)
    rng = np.random.default_rng(0)
    p = rng.random(20000)
    assert dm.expected_calibration_error(p, rng.random(20000) < p) < 0.02
    assert dm.expected_calibration_error(p, rng.random(20000) < 0.5) > 0.2
    r = dm.reliability([0.0, 1.0, 0.55], [0, 1, 1])
    assert r.count.sum() == 3 and r.count[0] == 1 and r.count[-1] == 1 and r.count[5] == 1


def test_decision_rates_count_both_errors_and_unsure():
    dec = np.array(["same", "same", "different", "unsure", "different", "unsure"])
    same = np.array([True, False, True, True, False, False])
    r = dm.decision_rates(dec, same)
    assert r["different_called_same"] == 1 and r["same_called_different"] == 1
    assert r["decision_error"] == pytest.approx(2 / 6)
    assert r["decision_error_decided"] == pytest.approx(2 / 4)
    assert r["unsure_fraction"] == pytest.approx(2 / 6)


def test_map_worked_number_and_ties_rank_misses_first():
    D = np.array([[NAN, 1, 2, 3], [1, NAN, 5, 6], [1, 2, NAN, 3], [1, 2, 3, NAN]], float)
    labels = [0, 1, 0, 0]
    # q0: miss, hit, hit -> (1/2 + 2/3)/2; q1 has no true match (skipped); q2, q3: hit, miss, hit -> (1 + 2/3)/2.
    assert dm.mean_average_precision(D, labels) == pytest.approx(((1 / 2 + 2 / 3) / 2 + 2 * (1 + 2 / 3) / 2) / 3)
    tie = np.array([[NAN, 1.0, 1.0], [1.0, NAN, 1.0], [1.0, 1.0, NAN]])
    assert dm.mean_average_precision(tie, [0, 0, 1]) == pytest.approx(0.5)  # the tied rival ranks first
    perfect = np.where(np.eye(4, dtype=bool), NAN, np.array([[0, 1, 9, 9], [1, 0, 9, 9], [9, 9, 0, 1], [9, 9, 1, 0.0]]))
    assert dm.mean_average_precision(perfect, [0, 0, 1, 1]) == 1.0


def test_matrix_pairs_leave_out_the_diagonal():
    d, same = dm.matrix_pairs(np.arange(9.0).reshape(3, 3), [0, 0, 1])
    assert d.tolist() == [1, 2, 3, 5, 6, 7] and same.tolist() == [True, False, True, False, False, False]


# --------------------------------------------------------------------------- exception


def test_a_roc_needs_both_kinds_of_pairs():
    with pytest.raises(ValueError, match="both"):
        dm.roc_curve([0.1, 0.2], [1, 1])
    with pytest.raises(ValueError, match="length"):
        dm.roc_curve([0.1, 0.2], [1])


def test_a_calibrated_p_still_shows_an_ece_that_shrinks_with_the_pairs():
    spread = np.random.default_rng(1).uniform(0.2, 0.8, 200)
    floor = dm.ece_of_a_calibrated_p(spread)
    assert 0.03 < floor < 0.09  # about 0.06: the docstring's number
    assert dm.ece_of_a_calibrated_p(np.full(2000, 0.5)) < dm.ece_of_a_calibrated_p(np.full(200, 0.5)) < 0.05
    # a miscalibrated p on as many pairs stands well above its floor
    same = np.random.default_rng(2).random(200) < spread
    assert dm.expected_calibration_error(np.clip(spread + 0.3, 0, 1), same) > 3 * floor


def test_balanced_weights_worked_number_and_both_kinds():
    w = dm.balanced_weights([True] * 100 + [False] * 1125)
    assert w[0] == pytest.approx(0.01) and w[-1] == pytest.approx(1 / 1125)
    with pytest.raises(ValueError, match="both"):
        dm.balanced_weights([True, True])


def test_weighted_ece_with_equal_weights_is_the_plain_one():
    p, y = [0.9, 0.9, 0.1, 0.1], [1, 0, 0, 0]
    assert dm.expected_calibration_error(p, y, weights=[2, 2, 2, 2]) == pytest.approx(0.25)
    # a pair weighted up moves its bin's observed share and its bin's weight
    assert dm.expected_calibration_error(p, y, weights=[3, 1, 1, 1]) == pytest.approx(4 / 6 * 0.15 + 2 / 6 * 0.1)


def test_balanced_ece_of_a_fifty_fifty_calibration_on_an_unbalanced_mix():
    """A p calibrated for a 50/50 mix, measured on 1 same pair in 10: near its floor; the same
    p pushed 0.3 towards "same" stands well above it."""
    rng = np.random.default_rng(4)
    n_s, n_d = 150, 1350
    # labels drawn from p itself in a 50/50 mix (p uniform), then 150 same and 1350 different kept
    p50 = rng.uniform(0.05, 0.95, 4000)
    y50 = rng.random(4000) < p50
    keep = np.r_[np.flatnonzero(y50)[:n_s], np.flatnonzero(~y50)[:n_d]]
    ece, floor = dm.balanced_ece(p50[keep], y50[keep])
    assert ece < 2.5 * floor and floor < 0.08
    worse, _ = dm.balanced_ece(np.clip(p50[keep] + 0.3, 0, 1), y50[keep])
    assert worse > 3 * floor
