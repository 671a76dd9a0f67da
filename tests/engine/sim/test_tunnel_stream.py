"""engine.sim.tunnel_stream: the simulated camera chain's detections."""

from __future__ import annotations

import numpy as np

from engine.sim.tunnel_stream import camera_names, simulate_chain


def test_rate_and_layout_worked_number():
    ev = simulate_chain(20, 1.0, 300.0, 500.0, seed=0)
    assert 0.85 * 6000 <= len(ev) <= 1.15 * 6000  # about 20 detections per second in total
    assert {e.camera for e in ev} == set(camera_names(20))
    assert all(0 <= e.t <= 300 for e in ev) and [e.t for e in ev] == sorted(e.t for e in ev)
    assert len({(e.camera, e.id) for e in ev}) == len(ev)
    assert ev[0].signature.shape == (4, 150) and ev[0].signature.dtype == np.float32


def test_a_vehicle_moves_downstream_at_a_plausible_speed():
    ev = simulate_chain(3, 1.0, 200.0, 500.0, seed=1)
    by = {}
    for e in ev:
        by.setdefault(e.vehicle, []).append(e)
    for sightings in by.values():
        for a, b in zip(sightings, sightings[1:]):
            assert b.camera > a.camera and 40 <= 3.6 * 500 / (b.t - a.t) <= 130


def test_deterministic_for_a_seed():
    a, b = simulate_chain(2, 1.0, 60.0, seed=3), simulate_chain(2, 1.0, 60.0, seed=3)
    assert [(e.id, e.t) for e in a] == [(e.id, e.t) for e in b]
