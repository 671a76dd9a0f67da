"""Handover accuracy: the paper's method against the fused score, side by side (issue 13).

    .venv/bin/python -m bench.bench_handover_fused [--sim-vehicles 300] [--sim-seed 0]

Data: ``../shared/data/cycles-dev/tunnel`` (30 path-traced vehicles, not our renderer; set
``VMATCH_SHARED_DATA``) and the simulated tunnel of engine.sim.tunnel (300 vehicles, seed 0,
rendered once into the temp cache the tests share). Methods, each on the same folder:

  * ``jelaca``: the paper's gate (40-130 km/h, +-30 % of the measured speed) + signature score
    + Hungarian (engine.handover.assignment, unchanged);
  * ``fused, no re-rank``: the learned timing likelihood + signature log-likelihood ratio,
    sliding-window Hungarian (engine.handover.online with stage 2 off);
  * ``fused + re-rank`` (the default): close calls also weigh shape, grey level and grey
    distribution.

Accuracy = share of cam2 vehicles given their true cam1 vehicle (a wrong "no match" counts as
wrong). The online timing model starts wide (sigma 0.3) and learns from its own confident
matches: the table also splits the accuracy into the first 20 vehicles (in cam2 order) and the
rest, reports how often each stage decided and the learned timing spread. Target (issue 13):
the default >= 0.97 on both sets.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

from bench.common import parser, run, shared_data
from engine.handover.assignment import load_handover_dir
from engine.handover.batch import handover_folder
from engine.sim.tunnel import cached_tunnel

TARGET = 0.97


def _score(res: dict, truth: dict, order: list[str]) -> tuple[float, float, float]:
    got = {a["template"]: a["candidate"] for a in res["assignments"]}
    ok = [got.get(t) == truth.get(t) for t in order]
    first, rest = ok[:20], ok[20:]
    return sum(ok) / len(ok), sum(first) / max(len(first), 1), (sum(rest) / len(rest)) if rest else float("nan")


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--sim-vehicles", type=int, default=300)
    ap.add_argument("--sim-seed", type=int, default=0)
    ap.add_argument("--subsets", type=int, default=40, help="random cycles-dev subsets for the stability line")
    args = ap.parse_args()
    shared = shared_data()
    sets = {}
    cyc = shared / "cycles-dev" / "tunnel"
    if cyc.is_dir():
        sets["cycles-dev tunnel (30)"] = cyc
    else:
        print(f"(cycles-dev not found at {cyc}: set VMATCH_SHARED_DATA)")
    cache = Path(tempfile.gettempdir()) / "vmatch-test-cache"
    sets[f"simulated tunnel ({args.sim_vehicles}, seed {args.sim_seed})"] = cached_tunnel(
        cache, n_vehicles=args.sim_vehicles, seed=args.sim_seed)
    rows, ok_all = [], True
    for name, d in sets.items():
        hs = load_handover_dir(d)
        order = [t.id for t in sorted(hs.templates, key=lambda v: (v.time, v.id))]
        for label, kw in (("jelaca (paper)", {"method": "jelaca"}),
                          ("fused, no re-rank", {"method": "fused", "rerank": False}),
                          ("fused + re-rank (default)", {"method": "fused"})):
            t0 = time.perf_counter()
            res = handover_folder(d, **kw)
            dt = time.perf_counter() - t0
            acc, first, rest = _score(res, hs.truth, order)
            fused = res.get("fused", {})
            st = fused.get("stages", {})
            stages = (f"{st['stage1']}/{st['stage2']} ({st['stage2_changed']} changed)" if st else "")
            sigma = fused.get("model", {}).get("timing_sigma")
            target = ""
            if "default" in label:
                target = f">= {TARGET}"
                ok_all &= acc >= TARGET
            rows.append([name, label, f"{acc:.4f}", f"{first:.3f}", f"{rest:.3f}", stages,
                         "" if sigma is None else f"{sigma:.4f}", f"{dt:.1f}", target,
                         ("yes" if acc >= TARGET else "NO") if target else ""])
    head = ["data", "method", "accuracy", "first 20", "rest", "stage 1/2 decided", "sigma log t", "s", "target",
            "ok"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    if cyc.is_dir():
        _stability(cyc, args.subsets)
    print(f"load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    return 0 if ok_all else 1


def _stability(root: Path, n: int, drop: int = 3) -> None:
    """Thirty vehicles decide a figure by single vehicles, and a cold start decides most of
    them: the default method again on ``n`` random subsets of the cycles-dev tunnel without
    ``drop`` vehicles (both cameras), each a tunnel the method has not seen in that order."""
    import numpy as np

    from engine.handover.batch import folder_sightings, fused_handover
    from engine.handover.fused import Limits

    hs = load_handover_dir(root)
    templates, candidates = folder_sightings(hs)
    rng = np.random.default_rng(0)
    accs = []
    for _ in range(n):
        gone = set(rng.choice([t.id for t in templates], drop, replace=False))
        gone_up = {hs.truth.get(t) for t in gone}  # the same vehicles at the upstream camera
        tpl = [s for s in templates if s.id not in gone]
        res = fused_handover(tpl, [s for s in candidates if s.id not in gone_up], Limits(hs.camera_distance_m))
        got = {a["template"]: a["candidate"] for a in res["assignments"]}
        accs.append(np.mean([got.get(s.id) == hs.truth[s.id] for s in tpl]))
    a = np.asarray(accs)
    print(f"\ncycles-dev tunnel without {drop} random vehicles, {n} subsets, default method: accuracy mean "
          f"{a.mean():.3f}, median {np.median(a):.3f}, min {a.min():.3f}, "
          f"subsets >= {TARGET}: {(a >= TARGET).mean():.0%}")


if __name__ == "__main__":
    sys.exit(run(main))
