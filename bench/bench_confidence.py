"""Calibrate and check the fit's ``confidence`` (engine.pose.confidence) on data that is not ours.

    .venv/bin/python -m bench.bench_confidence bench/results/bench_real_fit.json [--sets apollo,cycles]

Reads the rows ``bench/bench_real_fit.py --json`` wrote (each fit's azimuth error and its
evidence: ``choice_cost``, ``rival_cost``), splits them by image into two halves (even and
odd image index, so an image's five jittered boxes stay together), fits the logistic of
``engine.pose.confidence`` (A, B, C) by maximum likelihood on one half and prints, for the
other half and for everything: the reliability table (fits binned by confidence: mean
confidence against the share within 20 deg), the expected calibration error (ECE, the
bin-weighted mean gap) and the coefficients fitted on all rows, which are what the module
holds. The confidence the rows were fitted with is reported beside them.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from bench.common import parser, run
from engine.pose.confidence import confidence_features

BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0001)
RIGHT_DEG = 20.0


def features(rows: list[dict]) -> np.ndarray:
    """(N, 3): 1 and engine.pose.confidence's two features per row (a null rival: none)."""
    return np.array(
        [
            (
                1.0,
                *confidence_features(
                    float(r["choice_cost"]), math.inf if r["rival_cost"] is None else float(r["rival_cost"])
                ),
            )
            for r in rows
        ]
    )


def fit_logistic(X: np.ndarray, y: np.ndarray) -> np.ndarray:
    def nll(w):
        z = X @ w
        return float(np.sum(np.logaddexp(0.0, z) - y * z)) + 1e-3 * float(w[1:] @ w[1:])

    return minimize(nll, np.zeros(X.shape[1]), method="BFGS").x


def reliability(p: np.ndarray, y: np.ndarray) -> tuple[list[tuple], float]:
    rows, ece = [], 0.0
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        m = (p >= lo) & (p < hi)
        if m.any():
            rows.append((lo, min(hi, 1.0), int(m.sum()), float(p[m].mean()), float(y[m].mean())))
            ece += m.mean() * abs(p[m].mean() - y[m].mean())
    return rows, float(ece)


def show(label: str, p: np.ndarray, y: np.ndarray) -> None:
    rows, ece = reliability(p, y)
    print(f"{label}: n={len(y)}, right {y.mean():.0%}, ECE {ece:.3f}")
    for lo, hi, n, pc, fy in rows:
        print(f"   confidence {lo:.1f}-{hi:.1f}: {n:4d} fits, mean confidence {pc:.2f}, within 20 deg {fy:.2f}")


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("results", type=Path)
    ap.add_argument("--sets", default="apollo,cycles")
    ap.add_argument("--modes", default="box,jitter,nobox")
    a = ap.parse_args()
    report = json.loads(a.results.read_text())
    rows, half = [], []
    for key, block in report.items():
        name, mode = key.split("/")
        if name not in a.sets.split(",") or mode not in a.modes.split(","):
            continue
        images = sorted({r["name"] for r in block["rows"]})
        for r in block["rows"]:
            if "error" in r or r.get("choice_cost") is None:
                continue
            rows.append(r)
            half.append(images.index(r["name"]) % 2)
    half = np.array(half)
    X = features(rows)
    y = np.array([r["az_err"] <= RIGHT_DEG for r in rows], float)
    stored = np.array([r["confidence"] for r in rows], float)
    for train in (0, 1):
        w = fit_logistic(X[half == train], y[half == train])
        test = half != train
        show(
            f"fitted on half {train}, judged on half {1 - train} (A, B, C = {w.round(3).tolist()})",
            1.0 / (1.0 + np.exp(-(X[test] @ w))),
            y[test],
        )
    w = fit_logistic(X, y)
    show(f"fitted on all (A, B, C = {w.round(3).tolist()})", 1.0 / (1.0 + np.exp(-(X @ w))), y)
    show("as the rows were fitted (engine.pose.confidence at the time)", stored, y)


if __name__ == "__main__":
    run(main)
