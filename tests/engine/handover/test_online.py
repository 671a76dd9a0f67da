"""engine.handover.online: sliding-window Hungarian, deterministic whatever the arrival order,
restorable from its state; engine.handover.batch: the folder method on top of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.batch import crop_extras, fused_handover, handover_folder
from engine.handover.fused import Gaussian1, Limits
from engine.handover.online import PairMatcher, Sighting
from engine.sim.tunnel_stream import simulate_chain


def _pair_events(n_cameras=2, flow=1.0, duration=240.0, seed=0):
    ev = simulate_chain(n_cameras, flow, duration, 500.0, seed)
    cams = sorted({e.camera for e in ev})
    return [e for e in ev if e.camera == cams[0]], [e for e in ev if e.camera == cams[1]]


def _s(e):
    return Sighting(e.id, e.t, e.speed_kmh, e.signature, crop_extras(None, e.signature))


def _truth(up, down):
    by_v = {e.vehicle: e.id for e in up}
    return {e.id: by_v.get(e.vehicle) for e in down}


# --- smoke ----------------------------------------------------------------------------------


@pytest.mark.slow
def test_a_simulated_pair_is_matched():
    up, down = _pair_events()
    res = fused_handover([_s(e) for e in down], [_s(e) for e in up], Limits(500))
    truth = _truth(up, down)
    got = {a["template"]: a["candidate"] for a in res["assignments"]}
    acc = sum(got.get(t) == c for t, c in truth.items()) / len(truth)
    assert acc >= 0.95
    assert res["fused"]["model"]["timing_sigma"] < 0.1  # learned from 0.3


def test_lag_worked_number_of_the_docstring():
    pm = PairMatcher(Limits(500, 40, 130), step_s=1.0)
    pm.model.timing = Gaussian1(0.0, 0.04, n0=49.5)  # as if learned from 50 vehicles
    assert pm.model.timing.sigma_upper == pytest.approx(0.0489, abs=1e-4)
    assert pm.lag == pytest.approx(8 * 0.04 * math.exp(2 / math.sqrt(99)) * 45)
    assert pm.lag == pytest.approx(17.6, abs=0.01)
    pm.model.timing = Gaussian1(0.0, 0.04, n0=4.5)  # the same spread from 5 vehicles: look further
    assert pm.lag > 13
    pm.model.timing = Gaussian1(0.0, 0.5, n0=49.5)
    assert pm.lag == pytest.approx(45 - 3.6 * 500 / 130)  # at most the gate's width


def test_a_cold_pairs_window_reaches_its_18th_template_a_warm_ones_only_the_lag():
    """Issue 25: the cold start's first decisions wait for the vehicles the first fit needs."""
    pm = PairMatcher(Limits(500, 40, 130), step_s=1.0)
    pm.model.timing = Gaussian1(0.0, 0.04, n0=49.5)  # a settled spread: lag 17.6 s, but no match learned yet
    sig = np.ones((4, 40), np.float32)
    for k in range(20):
        pm.add_template(Sighting(f"t{k}", 100.0 + 3.0 * k, 80.0, sig))
    assert pm._end(101.0) == pytest.approx(154.0 + 1e-3)  # t1..t18 from 101 s: t18 = 154 s, past 101 + 17.6
    pm.templates.pop("t19"), pm.templates.pop("t18"), pm.templates.pop("t17")
    assert pm._end(101.0) == 101.0 + 120.0  # the 18th not yet seen: at most 120 s further
    pm.model.timing.add(np.zeros(10))  # 10 confident matches learned: warm
    assert pm._end(101.0) == pytest.approx(101.0 + pm.lag)


# --- exceptions -----------------------------------------------------------------------------


@pytest.mark.parametrize("step", [0.0, 100.0, "1"])
def test_bad_step_is_an_input_error(step):
    with pytest.raises(InputError):
        PairMatcher(Limits(500), step_s=step)


def test_unknown_method_is_an_input_error(tmp_path):
    with pytest.raises(InputError):
        handover_folder(tmp_path, method="best")


# --- cardinality ----------------------------------------------------------------------------


@pytest.mark.slow
def test_each_candidate_taken_once_each_template_decided_once():
    up, down = _pair_events(flow=2.0, duration=120.0, seed=3)
    pm = PairMatcher(Limits(500))
    for e in up:
        pm.add_candidate(_s(e))
    for e in down:
        pm.add_template(_s(e))
    dec = pm.flush()
    assert sorted(d.template for d in dec) == sorted(e.id for e in down)
    taken = [d.candidate for d in dec if d.candidate is not None]
    assert len(taken) == len(set(taken))
    assert all(0.0 <= d.confidence <= 1.0 for d in dec)


@pytest.mark.slow
def test_a_vehicle_seen_only_downstream_gets_no_match():
    up, down = _pair_events(seed=4)
    truth = _truth(up, down)
    lone = next(t for t, c in truth.items() if c is None) if None in truth.values() else None
    ev_up = [e for e in up]
    if lone is None:  # make one: drop a downstream vehicle's upstream sighting
        drop = up[len(up) // 2]
        ev_up = [e for e in up if e is not drop]
        lone = next(e.id for e in down if e.vehicle == drop.vehicle)
    res = fused_handover([_s(e) for e in down], [_s(e) for e in ev_up], Limits(500))
    assert lone in res["unmatched"]


def test_nothing_inside_the_gate_is_unmatched_not_an_error():
    sig = np.tile(np.linspace(0.1, 0.9, 40, dtype=np.float32), (4, 1))
    res = fused_handover([Sighting("t", 10.0, 80.0, sig)], [Sighting("c", 9.0, math.nan, sig)], Limits(500))
    assert res["assignments"] == [] and res["unmatched"] == ["t"]


# --- features -------------------------------------------------------------------------------


@pytest.mark.slow
def test_same_decisions_streamed_in_pieces_restored_midway_or_at_once():
    up, down = _pair_events(flow=1.5, duration=200.0, seed=5)
    lim = Limits(500)
    batch = PairMatcher(lim)
    for e in up:
        batch.add_candidate(_s(e))
    for e in down:
        batch.add_template(_s(e))
    want = [(d.template, d.candidate) for d in batch.flush()]

    events = sorted([("up", e) for e in up] + [("down", e) for e in down], key=lambda x: x[1].t)
    pm, got = PairMatcher(lim), []
    half = len(events) // 2
    for k, (side, e) in enumerate(events):
        (pm.add_candidate if side == "up" else pm.add_template)(_s(e))
        got += [(d.template, d.candidate) for d in pm.run()]
        if k == half:  # a restart: a fresh matcher from the state and the stored events
            state, taken = pm.state_dict(), {c for _, c in got if c is not None}
            pm = PairMatcher(lim, state=state)
            for side2, e2 in events[: k + 1]:
                if side2 == "up":
                    pm.add_candidate(_s(e2), taken=e2.id in taken)
                else:
                    pm.add_template(_s(e2))
    got += [(d.template, d.candidate) for d in pm.flush()]
    assert got == want


def test_re_ranking_reports_its_stage_and_the_paper_stays_available(shared_data):
    root = shared_data / "cycles-dev" / "tunnel"
    fused = handover_folder(root)
    paper = handover_folder(root, method="jelaca")
    assert "fused" not in paper and {"assignments", "unmatched"} == set(paper)
    st = fused["fused"]["stages"]
    assert st["stage1"] + st["stage2"] == 30 and 0 <= st["stage2_changed"] <= st["stage2"]
    right = sum(a["template"] == a["candidate"] for a in fused["assignments"])
    # measured 30 of 30 against the paper's 19; 27 leaves room for a different BLAS or OpenCV
    assert right >= 27 > sum(a["template"] == a["candidate"] for a in paper["assignments"])


def test_a_vehicle_at_the_speed_limit_with_rounded_times_stays_inside_the_gate():
    lim = Limits(500, 40, 130)
    assert lim.admits(13.8461) and not lim.admits(13.84)  # 13.84615 s rounded to 0.1 ms
    sig = np.tile(np.linspace(0.2, 0.8, 150, dtype=np.float32), (4, 1))
    up = Sighting("a", 100.0, math.nan, sig, crop_extras(None, sig))
    down = Sighting("b", 113.8461, 130.0, sig, crop_extras(None, sig))
    pm = PairMatcher(lim)
    pm.add_candidate(up)
    pm.add_template(down)
    assert [(d.template, d.candidate) for d in pm.flush()] == [("b", "a")]


def test_crop_extras_worked_number():
    img = np.full((96, 120), 0.5, np.float32)  # w 120, h 96
    sig = np.full((4, 150), 0.5, np.float32)
    ex = crop_extras(img, sig)
    assert ex["aspect"] == pytest.approx(math.log(0.8)) and ex["level"] == pytest.approx(math.log(0.501))
    assert len(ex["quantiles"]) == 10 and math.isnan(ex["chroma_rg"])
    rgb = np.zeros((96, 120, 3), np.float32)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 0.6, 0.3, 0.15
    ex = crop_extras(rgb, sig)
    assert ex["chroma_rg"] == pytest.approx(math.log(0.601 / 0.301), abs=1e-3)


def test_coverage_knows_when_the_upstream_camera_began():
    pm = PairMatcher(Limits(500, 40, 130))
    sig = np.tile(np.linspace(0.2, 0.8, 150, dtype=np.float32), (4, 1))
    assert pm._coverage(Sighting("t", 50.0, 90.0, sig), pm.model) == 1.0  # nothing seen upstream yet
    pm.add_candidate(Sighting("c", 100.0, math.nan, sig))
    pm.model.timing = Gaussian1(0.0, 0.04, n0=49.5)
    travel = 3.6 * 500 / 90.0  # 20 s at 90 km/h
    early = Sighting("e", 100.0 + travel - 5.0, 90.0, sig)  # would have left 5 s before the start
    late = Sighting("l", 100.0 + travel + 5.0, 90.0, sig)
    assert pm._coverage(early, pm.model) < 0.01 < 0.99 < pm._coverage(late, pm.model)
    assert PairMatcher(Limits(500), state=pm.state_dict()).up_start == 100.0  # survives a restart


def test_a_partner_at_the_upstream_cameras_first_detection_needs_the_cameras_start():
    """The upstream camera's first detection is the partner, but the template's own speed puts
    the departure 1.2 s earlier: from the first detection alone the partner looks unobservable;
    with the camera's start (its opening heartbeat at t = 0) the pair is taken."""
    rng = np.random.default_rng(3)
    sig = rng.uniform(0.2, 0.8, (4, 150)).astype(np.float32)
    others = [rng.uniform(0.2, 0.8, (4, 150)).astype(np.float32) for _ in range(3)]
    travel = 3.6 * 500 / 90.0  # 20 s at 90 km/h

    def run(start):
        pm = PairMatcher(Limits(500, 40, 130))
        pm.model.timing = Gaussian1(0.0, 0.015, n0=40.0)  # learned: 1.5 % spread
        if start is not None:
            pm.begin_upstream(start)
        pm.add_candidate(Sighting("first", 10.0, math.nan, sig, crop_extras(None, sig)))
        for k, o in enumerate(others):
            pm.add_candidate(Sighting(f"o{k}", 14.0 + 3 * k, math.nan, o, crop_extras(None, o)))
        noisy = sig + rng.normal(0, 0.03, sig.shape).astype(np.float32)
        pm.add_template(Sighting("tpl", 10.0 - 1.2 + travel, 90.0, noisy, crop_extras(None, noisy)))
        return {d.template: d.candidate for d in pm.flush()}

    assert run(None) == {"tpl": None}  # the first detection as the start: coverage 0.02
    assert run(0.0) == {"tpl": "first"}
    pm = PairMatcher(Limits(500))
    pm.begin_upstream(0.0)
    pm.begin_upstream(5.0)  # kept once set
    assert pm.up_start == 0.0
