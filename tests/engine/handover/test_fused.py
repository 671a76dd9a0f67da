"""engine.handover.fused: the learned distributions, the log-likelihood ratios, "no match"."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.fused import (
    OUTLIER,
    Gaussian1,
    GaussianN,
    Limits,
    PairModel,
    fisher_z,
    pair_extras,
    robust,
)


def _normal_logpdf(x, g: Gaussian1) -> float:
    """The Gaussian with the model's mean and spread: the reference the t is compared with."""
    return float(-0.5 * ((x - g.mu) / g.sigma) ** 2 - math.log(g.sigma * math.sqrt(2 * math.pi)))


# --- smoke ----------------------------------------------------------------------------------


def test_timing_worked_number_of_the_docstring():
    m = PairModel()
    m.timing = Gaussian1(0.0, 0.04, n0=30.0)  # as if learned from 31 vehicles: mu 0, sigma 0.04
    r = math.log(23.4 * 80 / (3.6 * 500))
    assert r == pytest.approx(0.039, abs=5e-4)
    width = math.log(130 / 40)
    assert _normal_logpdf(r, m.timing) + math.log(width) == pytest.approx(1.99, abs=0.02)
    t = float(m.timing.logpdf_t(np.array(r))) + math.log(width)
    assert t == pytest.approx(1.97, abs=0.02)
    assert float(m.timing_llr(np.array(r), width)) == pytest.approx(math.log(0.95 * math.exp(t) + 0.05))
    assert float(m.timing_llr(np.array(r), width)) == pytest.approx(1.93, abs=0.02)
    assert float(m.timing_llr(np.array(1.0), width)) == pytest.approx(math.log(0.05), abs=1e-6)  # the floor


def test_spread_blends_in_log_scale_worked_number():
    g = Gaussian1(0.0, 0.3, n0=0.5)
    assert g.sigma == pytest.approx(0.3)  # no data: the wide prior
    x = np.array([-0.04, 0.04] * 2 + [0.0])
    g.add(x)
    s = float(np.std(x, ddof=1))
    assert s == pytest.approx(0.04)
    assert g.sigma == pytest.approx(math.exp((1 * math.log(0.3) + 8 * math.log(0.04)) / 9), rel=1e-6)
    assert g.sigma == pytest.approx(0.050, abs=5e-4)  # the docstring's number
    assert g.dof == pytest.approx(4.5)


def test_one_sample_says_nothing_about_the_spread():
    g = Gaussian1(0.0, 0.3, n0=0.5)
    g.add([0.01])
    assert g.sigma == pytest.approx(0.3)
    assert g.mu == pytest.approx(0.01 / 1.5)  # ... but it does move the mean


def test_t_predictive_has_heavier_tails_while_the_spread_rests_on_few_samples():
    g = Gaussian1(0.0, 0.02, n0=3.5)  # dof 3.5: the docstring's "4 samples"
    drop_t = float(g.logpdf_t(0.0) - g.logpdf_t(3.5 * 0.02))
    drop_n = _normal_logpdf(0.0, g) - _normal_logpdf(3.5 * 0.02, g)
    assert drop_n == pytest.approx(6.125) and drop_t == pytest.approx(3.38, abs=0.01)
    many = Gaussian1(0.0, 0.02, n0=1e4)  # many samples: the Gaussian
    assert float(many.logpdf_t(0.05)) == pytest.approx(_normal_logpdf(0.05, many), abs=1e-2)


def test_fisher_z_and_limits_worked_numbers():
    assert fisher_z(np.array([0.8, 0.9])) == pytest.approx([1.0986, 1.4722], abs=1e-4)
    lim = Limits(500, 40, 130)
    assert lim.t_min == pytest.approx(13.846, abs=1e-3) and lim.t_max == pytest.approx(45.0)


# --- exceptions -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kw", [{"distance_m": 0}, {"v_min_kmh": 90, "v_max_kmh": 80}, {"v_max_kmh": float("nan")}, {"distance_m": True}]
)
def test_bad_limits_are_input_errors(kw):
    with pytest.raises(InputError):
        Limits(**kw)


# --- cardinality ----------------------------------------------------------------------------


def test_robust_ratio_is_bounded_both_ways():
    x = np.array([-50.0, -3.0, 0.0, 3.0, 50.0])
    y = robust(x)
    bound = math.log((1 - OUTLIER) / OUTLIER)
    assert np.all(np.abs(y) <= bound + 1e-9) and y[2] == pytest.approx(0.0)
    assert np.all(np.diff(y) > 0)  # still ordered


def test_pair_extras_missing_values_are_nan_not_zero():
    out = pair_extras({"level": -1.0}, {"level": -1.2, "aspect": 0.1})
    assert out["level"] == pytest.approx(0.2)
    assert math.isnan(out["aspect"]) and math.isnan(out["grey_shape"])
    q = list(np.linspace(-3, -0.5, 10))
    same_shape = pair_extras({"quantiles": q}, {"quantiles": [x + 0.4 for x in q]})["grey_shape"]
    assert same_shape == pytest.approx(math.log(1e-4))  # an exposure offset is no difference


# --- features -------------------------------------------------------------------------------


def test_state_round_trip_keeps_every_ratio():
    rng = np.random.default_rng(1)
    m = PairModel()
    m.learn(
        {
            "r": rng.normal(0, 0.04, 30),
            "z": rng.normal(1.5, 0.3, (30, 4)),
            "w": np.ones(30),
            "level": rng.normal(0.1, 0.1, 30),
        },
        {"z": rng.normal(0.8, 0.4, (200, 4)), "level": rng.normal(0, 0.5, 200)},
        30,
        29.0,
    )
    m2 = PairModel(4, m.to_dict())
    z = rng.normal(1.0, 0.5, (10, 4))
    assert np.array_equal(m.signature_llr(z), m2.signature_llr(z))
    assert m2.summary() == m.summary()
    assert m.signature_llr(np.full((1, 4), 1.5))[0] > 0 > m.signature_llr(np.full((1, 4), 0.3))[0]


def test_the_timing_trend_with_speed_is_learned_from_matches_and_kept_in_the_state():
    """Issue 25: fast readings take longer than predicted, slow ones shorter (r = b (x - c))."""
    rng = np.random.default_rng(2)
    x = np.log(rng.uniform(60, 125, 200))
    r = 0.06 * (x - x.mean()) + rng.normal(0, 0.02, 200)
    m = PairModel()
    assert m.speed.slope == 0.0 and m.speed.trend(math.log(100.0)) == 0.0  # nothing learned: no trend
    m.learn({"r": r, "x": x, "z": np.full((200, 4), 1.5), "w": np.ones(200)}, {}, 200, 200.0)
    vxx = float(((x - x.mean()) ** 2).sum())
    assert m.speed.slope == pytest.approx(0.06 * vxx / (vxx + 0.4), abs=0.01)  # shrunk by the ridge
    assert m.speed.trend(x.mean()) == pytest.approx(0.0, abs=1e-9)
    assert m.timing.sigma > 0.02  # the timing model took the residuals as measured (with no trend yet)
    m.learn({"r": r - m.speed.trend(x), "x": x, "z": np.full((200, 4), 1.5), "w": np.ones(200)}, {}, 200, 200.0)
    assert m.speed.slope == pytest.approx(0.06 * 2 * vxx / (2 * vxx + 0.4), abs=0.01)  # raw r restored
    m2 = PairModel(4, m.to_dict())
    assert m2.speed.slope == m.speed.slope and m2.summary() == m.summary()
    state = m.to_dict()
    del state["speed"]  # a state stored before the trend existed starts without one
    assert PairModel(4, state).speed.slope == 0.0


def test_signature_evidence_never_falls_as_the_likeness_rises():
    rng = np.random.default_rng(2)
    m = PairModel()
    # a tight "same" model and a broad "different" one: their quadratic ratio peaks and falls
    m.learn(
        {"r": rng.normal(0, 0.04, 40), "z": rng.normal(1.5, 0.2, (40, 4)), "w": np.ones(40)},
        {"z": rng.normal(0.8, 0.4, (400, 4))},
        40,
        40.0,
    )
    ladder = np.linspace(0.0, 2.99, 60)[:, None] * np.ones((1, 4))
    llr = m.signature_llr(ladder)
    assert np.all(np.diff(llr) >= -1e-9)
    mu, _ = m.same_z.params()
    excellent, typical = np.full((1, 4), 2.9), mu[None]
    assert m.signature_llr(excellent)[0] == pytest.approx(m.signature_llr(typical)[0])


def test_no_match_cost_follows_pi_and_the_number_of_candidates():
    m = PairModel()
    c = m.no_match_cost(np.array([1, 10]))
    # more candidates: each is less likely to be the partner, so "no match" is cheaper
    assert c[0] - c[1] == pytest.approx(math.log(10))
    assert c[0] == pytest.approx(math.log(0.9 / 0.1))  # one candidate, pi 0.9: +2.2 nats
    m.learn({"w": np.zeros(0)}, {}, 100, 100.0)  # 100 more templates, all matched
    assert m.pi > 0.95 and m.no_match_cost(np.array([10]))[0] > c[1]  # partners are the rule


def test_no_match_cost_worked_number_and_coverage():
    m = PairModel()
    m.matched, m.finalized = 95.0, 100.0  # pi 0.95
    assert float(m.no_match_cost(np.array([20]))[0]) == pytest.approx(-(math.log(20) + math.log(0.05 / 0.95)))
    assert -float(m.no_match_cost(np.array([20]))[0]) == pytest.approx(0.05, abs=0.01)  # the docstring
    # a template whose partner may have left before the upstream camera began: q = 0.95 * 0.53;
    # only "no match" takes the unseen share, each seen candidate keeps the prior pi / N
    half = float(m.no_match_cost(np.array([20]), np.array([0.5 / 0.95]))[0])
    assert -half == pytest.approx(math.log(20) + math.log(0.5 / 0.95), abs=1e-9)  # +2.4 nats needed
    cov = float(m.no_match_cost(np.array([20]), np.array([0.5]))[0])
    assert -cov == pytest.approx(2.40, abs=0.01)  # the module docstring's coverage 0.5
    early = float(m.no_match_cost(np.array([2]), np.array([0.26]))[0])
    assert early == pytest.approx(-0.46, abs=0.01)  # the method's worked number (-1.81 before)


def test_gaussian_n_learns_the_covariance():
    rng = np.random.default_rng(2)
    g = GaussianN(np.zeros(2), 1.0)
    X = rng.multivariate_normal([1, -1], [[0.04, 0.03], [0.03, 0.04]], 2000)
    g.add(X)
    mu, cov = g.params()
    assert mu == pytest.approx([1, -1], abs=0.02)
    assert cov[0, 1] == pytest.approx(0.03, abs=0.01)
