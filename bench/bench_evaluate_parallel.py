"""``vmatch evaluate recognition`` with 1 and 2 worker processes, side by side.

    .venv/bin/python bench/bench_evaluate_parallel.py [--data DIR] [--workers 2] [--json OUT]

Runs the CLI twice on the same folder (default ../shared/data/apollo-dev/galleries, 50 images,
boxes.json boxes), each with ``--no-cache`` (every image fitted, template views included) and
its own report folder, first ``--workers 1`` then ``--workers N``; prints both wall times,
their ratio (the parallel run's over the serial one's; the target on 2 cores is <= 0.6) and
whether the reports' figures are identical (every method's rates, mAP, ROC numbers and failed
fits: the printed JSON less its timings and report path). About 2 minutes on 2 idle cores;
``--repeat R`` alternates R pairs and keeps each side's fastest.

Measured at 9b0d3c4+ (2 cores, load average 1.1 / 2.3 after the runs): 68.2 s with one
process, 39.6 s with two (ratio 0.580; fits 57.7 -> 32.0 s), report figures identical (full
rank-1 at k = 1 0.6591). Runs beside other sessions' work gave 0.74-1.16: the ratio needs idle cores.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT.parent / "shared" / "data"


def run(folder: Path, workers: int, out: Path) -> tuple[float, dict]:
    """Wall seconds and the printed JSON of one ``vmatch evaluate recognition`` run."""
    cmd = [
        sys.executable,
        "-m",
        "app",
        "evaluate",
        "recognition",
        str(folder),
        "--no-cache",
        "--workers",
        str(workers),
        "--out",
        str(out),
    ]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return seconds, json.loads(done.stdout)


def figures(result: dict) -> dict:
    """What a report says, less what differs between runs (times, where it was written)."""
    return {k: v for k, v in result.items() if k not in ("timings_s", "report")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DATA / "apollo-dev" / "galleries")
    ap.add_argument("--workers", type=int, default=2, help="processes of the parallel run (default 2)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument(
        "--repeat",
        type=int,
        default=1,
        help="run the pair this many times, alternating, and keep each side's fastest (a machine "
        "shared with other work times noisily)",
    )
    a = ap.parse_args()
    t1 = tn = float("inf")
    load = []  # 1-minute load average after each run: other work on the machine skews the times
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(a.repeat):
            s1, r1 = run(a.data, 1, Path(tmp) / f"w1-{k}")
            load.append(os.getloadavg()[0])
            sn, rn = run(a.data, a.workers, Path(tmp) / f"w{a.workers}-{k}")
            load.append(os.getloadavg()[0])
            t1, tn = min(t1, s1), min(tn, sn)
    same = json.dumps(figures(r1), sort_keys=True) == json.dumps(figures(rn), sort_keys=True)
    ratio = tn / t1
    rank1 = {m: v["rank1_by_gallery_size"]["1"] for m, v in r1["methods"].items()}
    print(f"{'workers':>8s} {'wall s':>8s} {'fits s':>8s}")
    print(f"{1:>8d} {t1:8.1f} {r1['timings_s']['fits']:8.1f}")
    print(f"{a.workers:>8d} {tn:8.1f} {rn['timings_s']['fits']:8.1f}")
    print(f"ratio {ratio:.3f} ({'<=' if ratio <= 0.6 else '>'} 0.6); report figures identical: {same}")
    print(f"load average after each run: {', '.join(f'{x:.1f}' for x in load)} ({os.cpu_count()} cores)")
    print(f"{r1['n_images']} images; rank-1 at k=1: " + ", ".join(f"{m} {v:.4f}" for m, v in rank1.items()))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        w = str(a.workers)
        a.json.write_text(
            json.dumps(
                {
                    "data": str(a.data),
                    "images": r1["n_images"],
                    "wall_s": {"1": t1, w: tn},
                    "fits_s": {"1": r1["timings_s"]["fits"], w: rn["timings_s"]["fits"]},
                    "ratio": ratio,
                    "identical": same,
                    "rank1_k1": rank1,
                    "load": load,
                },
                indent=1,
            )
        )


if __name__ == "__main__":
    main()
