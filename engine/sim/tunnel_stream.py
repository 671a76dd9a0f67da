"""Simulated traffic through a chain of cameras, as detection events (no rendering).

Cameras ``cam01 .. camNN`` stand ``spacing_m`` apart. Vehicles enter the chain as a Poisson
stream of ``flow`` vehicles per second at a speed drawn in 60-110 km/h that drifts by 3 % (one
standard deviation) between cameras; each camera measures it with 2 % error. Each vehicle has
its own signatures (4 x N smooth profiles in [0, 1], like the row/column/diagonal means of a
rear view); each sighting sees them through its camera's gain and offset, shifted by up to 2
samples, with noise of 0.03 - so the correlation score separates vehicles well but not
perfectly. Labels are per camera (``cam03-000123``); ``truth`` maps each detection to its
vehicle. Only detections inside ``[0, duration_s]`` are kept, traffic being in steady state
(vehicles are already in the chain at 0). Worked number: 20 cameras, flow 1 vehicle/s, 300 s
-> about 300 detections per camera, 20 detections per second in total.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class StreamEvent:
    camera: str
    id: str
    t: float
    speed_kmh: float
    signature: np.ndarray  # (4, N) float32
    vehicle: int


def camera_names(n: int) -> list[str]:
    return [f"cam{k + 1:02d}" for k in range(n)]


def _profiles(rng, n: int, length: int) -> np.ndarray:
    """Smooth random profiles in [0, 1]: (n, 4, length)."""
    x = rng.normal(0, 1, (n, 4, length + 20)).cumsum(axis=2)
    k = np.ones(9) / 9
    x = np.apply_along_axis(lambda r: np.convolve(r, k, "same"), 2, x)[:, :, 10:-10]
    x -= x.min(axis=2, keepdims=True)
    x /= np.maximum(x.max(axis=2, keepdims=True), 1e-6)
    return (0.1 + 0.8 * x).astype(np.float32)


def simulate_chain(
    n_cameras: int = 20,
    flow: float = 1.0,
    duration_s: float = 300.0,
    spacing_m: float = 500.0,
    seed: int = 0,
    length: int = 150,
) -> list[StreamEvent]:
    """Detections of every camera inside [0, duration_s], sorted by time then camera."""
    rng = np.random.default_rng(seed)
    cams = camera_names(n_cameras)
    chain_s = (n_cameras - 1) * spacing_m / (60 / 3.6)  # slowest passage through the chain
    t_start = -chain_s - 30.0
    n = int(rng.poisson(flow * (duration_s - t_start)))
    t0 = np.sort(rng.uniform(t_start, duration_s, n))
    base = _profiles(rng, n, length)
    gains = rng.uniform(0.7, 1.3, n_cameras)
    offsets = rng.uniform(-0.1, 0.1, n_cameras)
    events, counters = [], [0] * n_cameras
    for v in range(n):
        speed = rng.uniform(60, 110)
        t = t0[v]
        for k in range(n_cameras):
            if k:
                speed = float(np.clip(speed * (1 + rng.normal(0, 0.03)), 40, 130))
                t += spacing_m / (speed / 3.6)
            if t > duration_s:
                break
            if t < 0:
                continue
            sig = np.roll(base[v], int(rng.integers(-2, 3)), axis=1) * gains[k] + offsets[k]
            sig = (sig + rng.normal(0, 0.03, sig.shape)).astype(np.float32)
            counters[k] += 1
            events.append(
                StreamEvent(
                    cams[k],
                    f"{cams[k]}-{counters[k]:06d}",
                    round(float(t), 4),
                    round(speed * (1 + rng.normal(0, 0.02)), 2),
                    sig,
                    v,
                )
            )
    events.sort(key=lambda e: (e.t, e.camera))
    return events
