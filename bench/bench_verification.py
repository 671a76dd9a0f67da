"""Decision quality: verification per method, calibration across sets, open-set recognition.

    .venv/bin/python -m bench.bench_verification [--data ../shared/data] [--work /tmp/vmatch-bench-ver]
                                                 [--json OUT.json]

Sets (each fitted once, cached under ``--work``/``$VMATCH_CACHE_DIR``): the synthetic 9 x 6
set twice (engine.sim.galleries, seeds 0 and 1, its boxes.json), the same as nir, cycles-dev
galleries without boxes (the data gives none beside the images) and with the manifest's boxes,
apollo-dev galleries with its boxes.json, and both with the manifests' known poses (an
ablation without pose-search errors). Printed:

1. per set and method: AUC, EER, TAR at FAR 1 % and 0.1 % of the NMD (engine.evaluation.
   verification_eval: every same pair, as many seeded different pairs);
2. calibration made on one set (``fit_method_calibration`` through ``run_verification``) and
   measured on another: ECE, decision error over all pairs and over the decided ones, unsure share;
   below it the ECE over *every* pair of the other set, weighed back to the calibration's 50/50
   mix (``decision_metrics.balanced_ece``): more pairs, a lower floor (apollo-dev: 1225 pairs,
   floor about 0.05 against 0.07 on the protocol's 200), and no luck of one draw of pairs;
3. open set (``open_set_rates``): half of a set's vehicles enrolled (then the other half, both
   averaged), every image a probe: the share of not-enrolled probes answered "not enrolled",
   against the share of enrolled probes wrongly answered so, with the calibration of 2.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from bench.common import parser, shared_data
from engine.evaluation.decision_metrics import balanced_ece
from engine.evaluation.fit_cache import FitCache
from engine.evaluation.gallery_folder import load_boxes, load_galleries
from engine.evaluation.recognition_eval import METHODS, distance_matrices, engine_distances, fit_gallery
from engine.evaluation.verification_eval import open_set_rates, run_verification


def _sets(data: Path, work: Path) -> dict[str, Path]:
    from engine.sim.galleries import simulate_gallery_set

    out = {}
    for spectrum in ("visible", "nir"):
        for seed in (0, 1):
            d = work / f"synthetic-{spectrum}-{seed}"
            if not (d / "boxes.json").is_file():
                shutil.rmtree(d, ignore_errors=True)
                simulate_gallery_set(d, spectrum, seed=seed)
            out[f"synthetic{'-nir' if spectrum == 'nir' else ''}-s{seed}"] = d
    cyc = data / "cycles-dev" / "galleries"
    if cyc.is_dir():
        out["cycles-dev (located)"] = cyc
        boxed = work / "cycles-dev-manifest-boxes"
        if not (boxed / "boxes.json").is_file():
            boxed.mkdir(parents=True, exist_ok=True)
            for v in cyc.iterdir():
                if v.is_dir() and not (boxed / v.name).exists():
                    (boxed / v.name).symlink_to(v.resolve())
            manifest = json.loads((cyc / "manifest.json").read_text())
            (boxed / "boxes.json").write_text(json.dumps({r["file"]: r["bbox"] for r in manifest["images"]}))
        out["cycles-dev (boxes)"] = boxed
    apo = data / "apollo-dev" / "galleries"
    if apo.is_dir():
        out["apollo-dev (boxes)"] = apo
    return out


_SET_FITS: dict = {}  # root -> (gallery, fits): each set's fits read from the cache once


def _matrix(root: Path, cache: FitCache, method: str):
    """The full NMD matrix of a set (cached like evaluate recognition's), labels and confidences."""
    if root not in _SET_FITS:
        g = load_galleries(root)
        _SET_FITS[root] = g, fit_gallery(g, cache, boxes=load_boxes(g))
    g, fits = _SET_FITS[root]
    D = cache.get_matrix(cache.matrix_key(method, fits.keys))
    if D is None or D.shape != (g.n_images,) * 2:
        D = distance_matrices(g.n_images, {method: engine_distances(fits.fits, method)})[0][method]
        cache.put_matrix(cache.matrix_key(method, fits.keys), D)
    conf = [0.0 if f is None else 1.0 if f.confidence is None else float(f.confidence) for f in fits.fits]
    return D, g.labels, np.asarray(conf)


def _pct(x) -> str:
    return "   n/a" if x is None or not np.isfinite(x) else f"{100 * x:5.1f}%"


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--data", default=str(shared_data()))
    ap.add_argument("--work", default="/tmp/vmatch-bench-ver")
    ap.add_argument(
        "--cache-dir", default=os.environ.get("VMATCH_CACHE_DIR") or str(Path("~/.cache/vmatch/fits").expanduser())
    )
    a = ap.parse_args()
    work = Path(a.work)
    work.mkdir(parents=True, exist_ok=True)
    sets = _sets(Path(a.data), work)
    cache = FitCache(a.cache_dir)
    runs = {name: run_verification(d, cache_dir=a.cache_dir) for name, d in sets.items()}
    for name in ("cycles-dev", "apollo-dev"):  # the ablation: the manifest's poses, no pose search
        d = Path(a.data) / name / "galleries"
        if (d / "manifest.json").is_file():
            runs[f"{name} (known poses)"] = run_verification(d, cache_dir=a.cache_dir, known_poses=True)
    report: dict = {"sets": {}, "cross": {}, "open_set": {}}

    print("1. Verification per set (NMD alone): AUC / EER / TAR@FAR 1% / TAR@FAR 0.1%")
    print(f"{'set':>24} {'pairs':>9} " + " ".join(f"{m:>30}" for m in METHODS))
    for name, r in runs.items():
        cells = [
            f"{v['auc']:.3f} {_pct(v['eer'])} {_pct(v['tar_at_far']['0.01'])} {_pct(v['tar_at_far']['0.001'])}"
            for v in (r["methods"][m] for m in METHODS)
        ]
        print(f"{name:>24} {r['pairs']['same']:>4}+{r['pairs']['different']:<4} " + " ".join(f"{c:>30}" for c in cells))
        report["sets"][name] = {k: v for k, v in r.items() if k != "made_calibration"}

    pairs = [
        ("synthetic-s0", "synthetic-s1"),
        ("synthetic-nir-s0", "synthetic-nir-s1"),
        ("cycles-dev (boxes)", "apollo-dev (boxes)"),
        ("apollo-dev (boxes)", "cycles-dev (boxes)"),
        ("synthetic-s0", "apollo-dev (boxes)"),
        ("cycles-dev (boxes)", "cycles-dev (located)"),
    ]
    print(
        "\n2. Calibrated on one set, measured on another: ECE (a calibrated p's ECE on as many pairs) / "
        "decision error (all) / error (decided) / unsure"
    )
    print(f"{'calibrated on -> measured on':>48} " + " ".join(f"{m:>30}" for m in METHODS))
    cals = {}
    for src, dst in pairs:
        if src not in runs or dst not in runs or runs[src]["made_calibration"] is None:
            continue
        cal = cals[src] = runs[src]["made_calibration"]
        r = run_verification(sets[dst], cache_dir=a.cache_dir, calibration=cal)
        ms = r["methods"]
        cells = [
            f"{ms[m]['ece']:.3f} ({ms[m]['ece_calibrated_floor']:.3f}) {_pct(ms[m]['decision_error'])} "
            f"{_pct(ms[m]['decision_error_decided'])} {_pct(ms[m]['unsure_fraction'])}"
            for m in METHODS
        ]
        print(f"{src + ' -> ' + dst:>48} " + " ".join(f"{c:>30}" for c in cells))
        report["cross"][f"{src} -> {dst}"] = {
            m: {
                k: ms[m][k]
                for k in ("ece", "ece_calibrated_floor", "decision_error", "decision_error_decided", "unsure_fraction")
            }
            for m in METHODS
        }
        every = []
        for m in METHODS:  # every pair of the set, weighted back to the calibration's 50/50 mix
            D, labels, conf = _matrix(sets[dst], cache, m)
            i, j = np.triu_indices(len(labels), k=1)
            ece, floor = balanced_ece(cal.method(m).p_same(D[j, i], conf[i], conf[j]), labels[i] == labels[j])
            every.append(f"{ece:.3f} ({floor:.3f})")
            report["cross"][f"{src} -> {dst}"][m].update({"ece_every_pair": ece, "ece_every_pair_floor": floor})
        print(f"{'  every pair, weighted 50/50: ECE (floor)':>48} " + " ".join(f"{c:>30}" for c in every))

    print("\n3. Open set (full method; half the vehicles enrolled, then the other half):")
    print(
        f"{'set (calibration)':>48} {'not enrolled -> not enrolled':>29} {'(called different)':>19} "
        f"{'enrolled -> not enrolled':>25} {'enrolled -> wrong same':>23}"
    )
    for src, dst in [
        ("synthetic-s0", "synthetic-s1"),
        ("cycles-dev (boxes)", "apollo-dev (boxes)"),
        ("apollo-dev (boxes)", "cycles-dev (boxes)"),
        ("synthetic-s0", "synthetic-s0"),
    ]:
        if src not in cals and src in runs:
            cals[src] = runs[src]["made_calibration"]
        if dst not in sets or cals.get(src) is None:
            continue
        D, labels, conf = _matrix(sets[dst], cache, "full")
        vehicles = np.unique(labels)
        rng = np.random.default_rng(0)
        order = rng.permutation(vehicles)
        halves = [order[: len(order) // 2], order[len(order) // 2 :]]
        rs = [open_set_rates(D, labels, conf, cals[src], "full", [int(v) for v in h]) for h in halves]
        keys = [k for k in rs[0] if k != "probes"]
        avg = {k: float(np.mean([r[k] for r in rs])) for k in keys}
        print(
            f"{dst + ' (' + src + ')':>48} {_pct(avg['not_enrolled_answered_not_enrolled']):>29} "
            f"{_pct(avg['not_enrolled_called_different']):>19} {_pct(avg['enrolled_answered_not_enrolled']):>25} "
            f"{_pct(avg['enrolled_wrong_gallery_same']):>23}"
        )
        report["open_set"][f"{dst} ({src})"] = avg
    if a.json:
        Path(a.json).write_text(json.dumps(report, indent=1, default=str))


if __name__ == "__main__":
    main()
