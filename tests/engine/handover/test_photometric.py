"""engine.handover.photometric: the camera pair's grey response learned from the traffic, and
the ``grey_map`` measurement it gives the re-rank (issue 25)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.handover.assignment import load_handover_dir
from engine.handover.batch import folder_sightings, fused_handover
from engine.handover.fused import Limits, PairModel, pair_extras
from engine.handover.photometric import PRIOR_TEMPLATES, GreyMap


def test_offset_and_distance_worked_numbers_of_the_docstring():
    g = GreyMap()
    for _ in range(20):
        g.add_template(np.full(10, 0.25), np.zeros((3, 10)))
    assert g.offset == pytest.approx(np.full(10, 20 * 0.25 / (PRIOR_TEMPLATES + 20)))
    assert g.offset[0] == pytest.approx(0.20)
    qa = np.linspace(0.3, -0.15, 10)
    off = qa - 0.02 * np.array([1, -1] * 5)  # residuals of +-0.02
    assert g.distance(qa, np.zeros(10), off) == pytest.approx(math.log(0.02))
    assert math.isnan(g.distance(None, np.zeros(10))) and math.isnan(g.distance(qa, np.zeros(9)))


def test_missing_or_malformed_quantiles_teach_nothing():
    g = GreyMap()
    g.add_template(None, np.zeros((2, 10)))
    g.add_template(np.zeros(10), [])
    g.add_template(np.full(10, np.nan), np.zeros((2, 10)))
    assert g.n == 0 and not g.offset.any()


def test_the_learned_offset_travels_with_the_state_and_old_states_still_load():
    m = PairModel()
    m.grey_map.add_template(np.full(10, 0.5), np.zeros((1, 10)))
    again = PairModel(state=m.to_dict())
    assert again.grey_map.offset == pytest.approx(m.grey_map.offset)
    old = m.to_dict()
    del old["grey_map"]
    old["same_x"]["grey_shape"] = old["same_x"].pop("grey_map")  # stored before grey_map existed
    old["diff_x"]["grey_shape"] = old["diff_x"].pop("grey_map")
    fresh = PairModel(state=old)
    assert fresh.grey_map.n == 0 and set(fresh.same_x) == set(m.same_x)


def test_grey_map_keeps_the_level_that_grey_shape_forgets():
    q = [math.log(x + 0.01) for x in np.linspace(0.1, 0.9, 10)]
    brighter = [x + 0.4 for x in q]  # the same distribution 0.4 log units brighter
    ex = pair_extras({"quantiles": brighter}, {"quantiles": q})
    assert ex["grey_shape"] == pytest.approx(math.log(1e-4))  # its own offset removed: identical
    # fresh priors (same: 0.3 per quantile, different: 0.6): 0.4 apart is -0.27 nats, 0 apart -7.0
    assert ex["grey_map"] == pytest.approx(0.5 * 10 * (0.4 / 0.3) ** 2 * (1 - 0.25) - 10 * math.log(2), abs=0.05)
    assert GreyMap().divergence(q, q) == pytest.approx(-10 * math.log(2), abs=0.05)
    assert ex["grey_map"] == pytest.approx(GreyMap().divergence(brighter, q))
    g = GreyMap()
    rng = np.random.default_rng(0)
    for _ in range(200):  # a camera pair whose downstream side is 0.4 brighter, other vehicles +-0.5
        g.add_match(np.add(brighter, rng.normal(0, 0.02, 10)), q, 1.0)
        g.add_template(brighter, [np.add(q, rng.normal(0, 0.5, 10))])
    assert pair_extras({"quantiles": brighter}, {"quantiles": q}, g)["grey_map"] < -10  # for the pair
    assert g.divergence(q, q) > 10  # the level the cameras do not give: against it
    assert math.isnan(g.divergence(None, q)) and math.isnan(g.divergence(q, q[:9]))


def test_the_grey_gaussians_travel_with_the_state_and_missing_ones_teach_nothing():
    g = GreyMap()
    g.add_match(np.full(10, 0.3), np.zeros(10), 0.8)
    g.add_match(np.full(10, np.nan), np.zeros(10), 1.0)
    g.add_match(None, np.zeros(10), 1.0)
    g.add_template(np.full(10, 0.1), np.zeros((3, 10)))
    assert g.same.n == pytest.approx(0.8) and g.diff.n == 3
    again = GreyMap(g.to_dict())
    q = np.linspace(-2, 0, 10)
    assert again.divergence(q + 0.2, q) == g.divergence(q + 0.2, q)
    old = g.to_dict()
    del old["same"], old["diff"]  # stored before the Gaussians existed
    assert GreyMap(old).same.n == 0 and GreyMap(old).n == g.n


def test_on_look_alike_cars_the_learned_response_is_the_true_pairs_and_separates_them(shared_data):
    """apollo-dev/tunnel (120 look-alike cars, another lamp, sensor and gamma at cam2): the
    offset learned from all gated pairs matches the true pairs' mean difference, and grey_map
    (the "same" Gaussian taught the true pairs here) tells true pairs from gated others better
    than the RMS distance and grey_shape do (measured AUC 0.89 against 0.81 and 0.77). The
    default method gives 118 of 120 with none unmatched (104 and 6 before issue 25; 115 and 1
    with the RMS distance as grey_map, before the speed trend; 116 before the cold look-back)."""
    root = shared_data / "apollo-dev" / "tunnel"
    hs = load_handover_dir(root)
    templates, candidates = folder_sightings(hs)
    lim = Limits(hs.camera_distance_m)
    g = GreyMap()
    up = {c.id: c for c in candidates}
    same, diff = [], []
    for t in templates:
        gated = [c for c in candidates if lim.admits(t.t - c.t)]
        g.add_template(t.extras["quantiles"], [c.extras["quantiles"] for c in gated])
        g.add_match(t.extras["quantiles"], up[hs.truth[t.id]].extras["quantiles"], 1.0)
    true_off = np.mean(
        [np.subtract(t.extras["quantiles"], up[hs.truth[t.id]].extras["quantiles"]) for t in templates], axis=0
    )
    assert np.abs(g.offset - true_off).max() < 0.03
    for t in templates:
        for c in candidates:
            if lim.admits(t.t - c.t):
                x = pair_extras(t.extras, c.extras, g)
                rms = g.distance(t.extras["quantiles"], c.extras["quantiles"])
                (same if hs.truth[t.id] == c.id else diff).append((x["grey_map"], rms, x["grey_shape"]))
    s, d = np.asarray(same), np.asarray(diff)

    def auc(k):
        return float((s[:, k][:, None] < d[:, k][None, :]).mean())

    assert auc(0) > auc(1) + 0.05 and auc(1) > auc(2) + 0.01 and auc(0) > 0.86
    res = fused_handover(templates, candidates, lim)
    right = sum(a["candidate"] == hs.truth[a["template"]] for a in res["assignments"])
    assert right >= 114 and len(res["unmatched"]) <= 2  # measured 118 and 0; room for another BLAS
