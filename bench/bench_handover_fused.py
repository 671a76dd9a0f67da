"""Handover accuracy: the paper's method against the fused score, side by side (issues 13, 25).

    .venv/bin/python -m bench.bench_handover_fused [--sim-vehicles 300] [--sim-seeds 0,1,2] [--show-wrong]

Data: ``../shared/data/apollo-dev/tunnel`` (120 look-alike full-size cars, other lamps, sensor
and gamma at cam2) and ``../shared/data/cycles-dev/tunnel`` (30 path-traced vehicles; neither is
our renderer; set ``VMATCH_SHARED_DATA``) and the simulated tunnel of engine.sim.tunnel (300
vehicles, seeds 0-2, rendered once into the temp cache the tests share). Methods, each on the
same folder:

  * ``jelaca``: the paper's gate (40-130 km/h, +-30 % of the measured speed) + signature score
    + Hungarian (engine.handover.assignment, unchanged);
  * ``fused, no re-rank``: the learned timing likelihood + signature log-likelihood ratio,
    sliding-window Hungarian (engine.handover.online with stage 2 off);
  * ``fused + re-rank`` (the default): every pair also weighs shape, grey level and the grey
    map through the camera pair's learned photometric response.

Accuracy = share of cam2 vehicles given their true cam1 vehicle (a wrong "no match" counts as
wrong). The online timing model starts wide (sigma 0.3) and learns from its own confident
matches: the table also splits the accuracy into the first 20 vehicles (in cam2 order) and the
rest, reports how often each stage decided and the learned timing spread; ``--show-wrong``
prints each wrong decision's evidence. Stability: 40 random subsets of apollo-dev without 10
vehicles (target mean >= 0.96, min >= 0.90) and of cycles-dev without 3. Targets (issues 13,
25): the default >= 0.97 on every set.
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
    ap.add_argument("--sim-seeds", default="0,1,2", help="comma-separated seeds of the simulated tunnel")
    ap.add_argument("--subsets", type=int, default=40, help="random subsets per set for the stability lines")
    ap.add_argument("--show-wrong", action="store_true", help="print the default method's wrong decisions' evidence")
    args = ap.parse_args()
    shared = shared_data()
    sets = {}
    cyc = shared / "cycles-dev" / "tunnel"
    apo = shared / "apollo-dev" / "tunnel"
    for name, d in (("apollo-dev tunnel (120)", apo), ("cycles-dev tunnel (30)", cyc)):
        if d.is_dir():
            sets[name] = d
        else:
            print(f"({name} not found at {d}: set VMATCH_SHARED_DATA)")
    cache = Path(tempfile.gettempdir()) / "vmatch-test-cache"
    for seed in (int(x) for x in args.sim_seeds.split(",") if x.strip()):
        sets[f"simulated tunnel ({args.sim_vehicles}, seed {seed})"] = cached_tunnel(
            cache, n_vehicles=args.sim_vehicles, seed=seed
        )
    rows, ok_all = [], True
    for name, d in sets.items():
        hs = load_handover_dir(d)
        order = [t.id for t in sorted(hs.templates, key=lambda v: (v.time, v.id))]
        for label, kw in (
            ("jelaca (paper)", {"method": "jelaca"}),
            ("fused, no re-rank", {"method": "fused", "rerank": False}),
            ("fused + re-rank (default)", {"method": "fused"}),
        ):
            t0 = time.perf_counter()
            res = handover_folder(d, **kw)
            dt = time.perf_counter() - t0
            acc, first, rest = _score(res, hs.truth, order)
            fused = res.get("fused", {})
            st = fused.get("stages", {})
            stages = f"{st['stage1']}/{st['stage2']} ({st['stage2_changed']} changed)" if st else ""
            sigma = fused.get("model", {}).get("timing_sigma")
            target = ""
            if "default" in label:
                target = f">= {TARGET}"
                ok_all &= acc >= TARGET
            if "default" in label and args.show_wrong:
                _show_wrong(name, res, hs.truth)
            rows.append(
                [
                    name,
                    label,
                    f"{acc:.4f}",
                    f"{first:.3f}",
                    f"{rest:.3f}",
                    stages,
                    "" if sigma is None else f"{sigma:.4f}",
                    f"{dt:.1f}",
                    target,
                    ("yes" if acc >= TARGET else "NO") if target else "",
                ]
            )
    head = ["data", "method", "accuracy", "first 20", "rest", "stage 1/2 decided", "sigma log t", "s", "target", "ok"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    if apo.is_dir():
        ok_all &= _stability(apo, args.subsets, drop=10, target=(0.96, 0.90))
    if cyc.is_dir():
        _stability(cyc, args.subsets)
    print(f"load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    return 0 if ok_all else 1


def _show_wrong(name: str, res: dict, truth: dict) -> None:
    """Each wrong decision of the default method with its evidence (engine.handover.evidence)."""
    got = {a["template"]: a for a in res["assignments"]}
    none = res["fused"].get("unmatched_evidence", {})
    for t in res["fused"]["order"]:
        a = got.get(t)
        if (a["candidate"] if a else None) != truth.get(t):
            ev = a["evidence"] if a else none.get(t, {})
            print(f"{name}: {t} -> {a['candidate'] if a else None} (truth {truth.get(t)}): {ev}")


def _stability(root: Path, n: int, drop: int = 3, target: tuple[float, float] | None = None) -> bool:
    """A small set decides a figure by single vehicles, and a cold start decides many of
    them: the default method again on ``n`` random subsets of a tunnel without ``drop``
    vehicles (both cameras), each a tunnel the method has not seen in that order. ``target``
    = (mean, min) the subsets' accuracies must reach (issue 25: apollo-dev without 10, 0.96
    and 0.90); True when met or none is set."""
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
    ok = target is None or (a.mean() >= target[0] and a.min() >= target[1])
    goal = "" if target is None else f" (target mean >= {target[0]}, min >= {target[1]}: {'yes' if ok else 'NO'})"
    print(
        f"\n{root.parent.name}/{root.name} without {drop} random vehicles, {n} subsets, default method: accuracy "
        f"mean {a.mean():.3f}, median {np.median(a):.3f}, min {a.min():.3f}, "
        f"subsets >= {TARGET}: {(a >= TARGET).mean():.0%}{goal}"
    )
    return ok


if __name__ == "__main__":
    sys.exit(run(main))
