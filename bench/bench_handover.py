"""Handover speed (Jelača et al.: 9.3 ms per pair in C++ on a 1.86 GHz core), side by side.

Measures, in one run, medians of:
  * the four signatures of one crop (target <= 0.2 ms), over crops 60-220 px wide;
  * all 300 x 300 pairs, 4 directions, 3 parts, every shift, batched (target <= 0.5 s) against
    the per-pair Python loop of the same maths (``correlations_reference``, timed on a sample of
    pairs and scaled to 90,000 pairs; target: batched >= 50x faster);
  * a window of 100 templates x 100 candidates: gates + scores of the gated pairs (blocks of
    16 templates against their candidates) + Hungarian (target <= 20 ms); also without the
    gated blocks for comparison.
Crop contents are random vehicle-like images (timing does not depend on content).
Run: ``.venv/bin/python -m bench.bench_handover [--repeat 7]``.
"""

from __future__ import annotations

import os
import statistics
import sys
import time

import numpy as np

from bench.common import parser, run
from engine.handover.assignment import Gate, assign
from engine.handover.signatures import (
    compute_signatures,
    correlation_matrix,
    correlations_reference,
    vehicle_scores,
)

BEST: dict[str, float] = {}


def _median_s(fn, repeat: int, name: str | None = None) -> float:
    """Median wall time of ``repeat`` calls (the fastest is kept in BEST[name])."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    if name:
        BEST[name] = min(times)
    return statistics.median(times)


def _crops(n: int, rng) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        w = int(rng.integers(60, 221))
        h = int(w * rng.uniform(0.7, 1.2))
        img = rng.normal(0.3, 0.1, (h, w)).astype(np.float32)
        img[h // 5 : h // 2, w // 5 : 4 * w // 5] *= 0.3  # a rear window
        out.append(np.clip(img, 0, 1))
    return out


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--loop-pairs", type=int, default=40, help="pairs the per-pair loop is timed on")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    load0 = os.getloadavg()[0]

    crops = _crops(300, rng)
    compute_signatures(crops[0])  # warm caches
    per_crop = statistics.median(_median_s(lambda c=c: compute_signatures(c), 5) for c in crops[:100])
    sigs = np.stack([compute_signatures(c) for c in crops])
    cand = np.stack([compute_signatures(c) for c in _crops(300, rng)])

    correlation_matrix(sigs[:10], cand[:10])
    batched = _median_s(lambda: correlation_matrix(sigs, cand), args.repeat, "batched")
    pairs = [(int(rng.integers(300)), int(rng.integers(300))) for _ in range(args.loop_pairs)]
    loop_pair = statistics.median(
        _median_s(lambda i=i, j=j: correlations_reference(sigs[i], cand[j]), 1) for i, j in pairs
    )
    loop_all = loop_pair * 300 * 300
    # The same numbers from both (checked on the sampled pairs).
    R = correlation_matrix(sigs, cand)
    err = max(float(np.abs(R[i, j] - correlations_reference(sigs[i], cand[j])).max()) for i, j in pairs[:10])

    gate = Gate(500, 40, 130, 0.3)
    t_enter = np.sort(rng.uniform(0, 200, 100)) + 25
    speeds = rng.uniform(60, 110, 100)
    t_exit = t_enter - 500 / (speeds * rng.uniform(0.95, 1.05, 100) / 3.6)

    def window(gated: bool = True):
        ok = gate.mask(t_enter, speeds, t_exit)
        ps = vehicle_scores(correlation_matrix(sigs[:100], cand[:100], pairs=ok if gated else None))
        return assign(ps.score, ok & ~ps.different)

    window()
    win = _median_s(window, max(args.repeat, 11), "window")
    win_all = _median_s(lambda: window(False), max(args.repeat, 11), "window_all")
    gated_per_template = float(gate.mask(t_enter, speeds, t_exit).sum(axis=1).mean())

    rows = [
        ("signature of one crop (4 directions)", per_crop * 1e3, "ms", "<= 0.2", per_crop * 1e3 <= 0.2),
        ("300x300 pairs batched (4 dir, 3 parts, all shifts)", batched, "s", "<= 0.5", batched <= 0.5),
        ("  fastest of the runs", BEST["batched"], "s", "", True),
        ("300x300 pairs per-pair loop (extrapolated)", loop_all, "s", "reference", True),
        ("speed-up batched vs loop", loop_all / batched, "x", ">= 50", loop_all / batched >= 50),
        ("batched per pair", batched / 90000 * 1e3, "ms", "paper 9.3 (C++)", True),
        ("window 100x100 incl. gates + Hungarian", win * 1e3, "ms", "<= 20", win * 1e3 <= 20),
        ("  fastest of the runs", BEST["window"] * 1e3, "ms", "", True),
        ("  same, scoring all 10,000 pairs (no gated blocks)", win_all * 1e3, "ms", "for comparison", True),
    ]
    print(f"{'measure (medians)':52s} {'value':>12s}  {'unit':4s} {'target':>16s}  ok")
    for name, v, unit, target, ok in rows:
        print(f"{name:52s} {v:12.4f}  {unit:4s} {target:>16s}  {'yes' if ok else 'NO'}")
    print(
        f"max |batched - loop| over sampled pairs: {err:.2e}; "
        f"gated candidates per template in the window: {gated_per_template:.1f}"
    )
    print(
        f"load average (1 min) at start / end: {load0:.2f} / {os.getloadavg()[0]:.2f} "
        f"on {os.cpu_count()} CPUs (medians are inflated on a busy machine)"
    )
    return 0 if all(r[4] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(run(main))
