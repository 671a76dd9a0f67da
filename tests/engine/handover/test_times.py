"""Times of the online matcher: bounded, never stalling on float resolution, a poisoned stored
state refused at load, empty stretches skipped without changing a decision."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.batch import fused_handover
from engine.handover.fused import Limits
from engine.handover.online import PairMatcher, Sighting
from engine.handover.times import MAX_ABS_TIME_S, check_time, next_boundary


def _sight(label, t, speed=80.0, seed=0):
    sig = np.random.default_rng(seed).random((4, 60)).astype(np.float32)
    return Sighting(label, t, speed, sig, {})


# --- smoke ----------------------------------------------------------------------------------


def test_next_boundary_worked_numbers():
    assert next_boundary(100.0, 1.0, 3600.4) == 3601.0
    assert next_boundary(100.0, 1.0, 100.5) == 101.0
    assert next_boundary(None, 1.0, 100.5) == 101.0
    assert next_boundary(100.0, 1.0, 99.0) == 101.0  # an open template before the next boundary


# --- exceptions -----------------------------------------------------------------------------


@pytest.mark.parametrize("t", [1e17, -1e17, math.inf, -math.inf, math.nan, 1e308, MAX_ABS_TIME_S * 1.01])
def test_times_beyond_the_bound_are_refused(t):
    with pytest.raises(InputError, match="seconds within"):
        check_time(t)
    pm = PairMatcher(Limits(500.0))
    with pytest.raises(InputError):
        pm.add_template(_sight("a", t))
    with pytest.raises(InputError):
        pm.add_candidate(_sight("b", t))
    with pytest.raises(InputError):
        pm.heartbeat(up=t)


@pytest.mark.parametrize("key", ["last_step", "up_clock", "down_clock", "clock_needed", "up_start"])
def test_a_poisoned_stored_state_is_refused_not_looped_on(key):
    # the state a matcher of an earlier version persisted after events at t ~ 1e17
    with pytest.raises(InputError, match="corrupt"):
        PairMatcher(Limits(500.0), state={key: 1e17})


@pytest.mark.parametrize(
    "distance,vmin,vmax", [(1e308, 40, 130), (1e7, 40, 130), (500, 1e-300, 130), (500, 40, 1e308), (500, 130, 40)]
)
def test_gate_numbers_out_of_range_are_refused(distance, vmin, vmax):
    with pytest.raises(InputError):
        Limits(distance, vmin, vmax)


# --- feature --------------------------------------------------------------------------------


def test_a_day_without_traffic_costs_one_step_and_changes_nothing():
    early = [
        (_sight(f"c{i}", 10.0 + 5 * i, math.nan, seed=i), _sight(f"t{i}", 32.5 + 5 * i, 80.0, seed=i)) for i in range(5)
    ]
    late = [
        (_sight(f"c{i}", 86_400.0 + 5 * i, math.nan, seed=i), _sight(f"t{i}", 86_422.5 + 5 * i, 80.0, seed=i))
        for i in range(5, 10)
    ]
    cands = [c for c, _ in early + late]
    tpls = [t for _, t in early + late]
    res = fused_handover(tpls, cands, Limits(500.0), 4)
    assert {(a["template"], a["candidate"]) for a in res["assignments"]} == {(f"t{i}", f"c{i}") for i in range(10)}
    pm = PairMatcher(Limits(500.0))
    for c in cands:
        pm.add_candidate(c)
    for t in tpls:
        pm.add_template(t)
    decisions = pm.flush()
    assert len(decisions) == 10
    assert pm.stats["steps"] <= 10  # one step per decision at most, not one per second of the day


def test_times_near_the_bound_still_advance():
    pm = PairMatcher(Limits(500.0), step_s=0.05)
    t0 = MAX_ABS_TIME_S - 100.0
    pm.add_candidate(_sight("c", t0, math.nan))
    pm.add_template(_sight("t", t0 + 22.5))
    assert len(pm.flush()) == 1
