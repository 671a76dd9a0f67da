"""Shape evidence: do the fitted proportions belong to the vehicle (issue #26)?

    .venv/bin/python -m bench.bench_shape [--sets apollo,traffic,cycles] [--workers 1] [--json OUT]

Sets (read in place, never copied): ``apollo`` = apollo-dev/galleries (10 ApolloCar3D cars x
5), ``traffic`` = apollo-dev/traffic (30 x 5), ``cycles`` = cycles-dev/galleries (8 Kenney
vehicles x 5). Each image is fitted as ``vmatch evaluate recognition`` fits it
(engine.evaluation.recognition_eval.fit_gallery with its FitCache under ``--cache-dir``,
default ~/.cache/vmatch/fits, the default recipe: template views on), inside the set's box
(its boxes.json, else the manifest's projected boxes), so the cached fits are shared. Then
``engine.evidence.shape.shape_of`` reads each fit's proportions.

Printed per set, per parameter of engine.evidence.shape.PARAMETERS (ln ratios): the spread of
one vehicle's images ``within`` (pooled sd about each vehicle's mean) against ``between`` (sd of
the vehicles' means) and their ratio (#26: <= 1/3), the same over the images that read it to an sd of at most SEEN_SD
(``reliable``), medians of |difference| over
same-vehicle and different-vehicle pairs, and the truth's between-vehicle sd for the two
ratios the manifest gives (``dims_lwh_m``: ln L/H, ln W/H); the share of same-vehicle pairs that
agree on the category (#26: >= 90 %) against the share that agree on the fit's template today,
the category against the manifest's; the ROC AUC of ``shape_distance`` for same against
different pairs, over all pairs and over the pairs of one true colour name; the median ms of
``shape_of`` per fit (wall, and CPU over all threads; not quiet unless the machine is). Ground
truth is read for reporting only. Exit 1 when #26's shape must-show (every ratio <= 1/3 and
category agreement >= 90 %, on every set asked) fails.

Measured (all three sets, not quiet): not met; the figures are in engine/evidence/shape.py's
docstring (ln L/H within / between 1.95, 1.10, 0.81; category agreement 34, 29, 40 % against
today's template 33, 46, 28 %). About 1 min from cached fits.
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from bench.common import parser, record, run, shared_data, table

SETS = {"apollo": "apollo-dev/galleries", "traffic": "apollo-dev/traffic", "cycles": "cycles-dev/galleries"}


def fitted(root: Path, cache_dir: Path, workers: int):
    """(gallery, fits, manifest) of one set, fitted like ``vmatch evaluate recognition`` with boxes."""
    from engine.evaluation.recognition_eval import FitCache, fit_gallery, load_boxes, load_galleries

    gallery = load_galleries(root)
    man = json.loads((root / "manifest.json").read_text())
    boxes = load_boxes(gallery) or {r["file"]: tuple(r["bbox"]) for r in man["images"]}
    out = fit_gallery(gallery, FitCache(cache_dir), progress="log", boxes=boxes, workers=workers)
    return gallery, out.fits, man


def spreads(values: np.ndarray, labels: np.ndarray) -> tuple[float, float, float, float]:
    """(within sd, between sd, median |diff| same pairs, median |diff| different pairs) of
    one parameter over the images with a finite value (NaN where too few)."""
    ok = np.isfinite(values)
    v, lab = values[ok], labels[ok]
    groups = [v[lab == g] for g in np.unique(lab)]
    dof = sum(len(g) - 1 for g in groups)
    within = math.sqrt(sum(((g - g.mean()) ** 2).sum() for g in groups) / dof) if dof > 0 else math.nan
    means = [g.mean() for g in groups if len(g)]
    between = float(np.std(means, ddof=1)) if len(means) > 1 else math.nan
    diff = np.abs(v[:, None] - v[None, :])
    same = lab[:, None] == lab[None, :]
    iu = np.triu_indices(len(v), 1)
    d, s = diff[iu], same[iu]
    med = lambda x: float(np.median(x)) if len(x) else math.nan  # noqa: E731
    return within, between, med(d[s]), med(d[~s])


def pair_auc(D: np.ndarray, same: np.ndarray, mask: np.ndarray) -> float:
    """ROC AUC of distances D (lower = same) over the unordered pairs in ``mask``."""
    from engine.evaluation.decision_metrics import auc, roc_curve

    iu = np.triu_indices(len(D), 1)
    d, s, m = D[iu], same[iu], mask[iu]
    keep = m & np.isfinite(d)
    if s[keep].all() or not s[keep].any():
        return math.nan
    return auc(roc_curve(d[keep], s[keep]))


def report_set(name: str, root: Path, cache_dir: Path, workers: int) -> dict:
    from engine.evidence.shape import PARAMETERS, SEEN_SD, shape_distance, shape_of

    gallery, fits, man = fitted(root, cache_dir, workers)
    names = gallery.image_names()
    vehicles = {v["vehicle_id"]: v for v in man["vehicles"]}
    keep = [i for i, f in enumerate(fits) if f is not None]
    descs, ms, cpu = {}, [], []
    for i in keep:
        try:
            c0 = time.process_time()
            descs[i] = shape_of(fits[i])
            cpu.append(1e3 * (time.process_time() - c0))
            ms.append(descs[i].ms)
        except Exception as exc:  # reported, never silent: a fit without a readable shape
            print(f"  {names[i]}: no shape ({exc})")
    idx = sorted(descs)
    labels = np.array([names[i].split("/")[0] for i in idx])
    rows, ratios = [], {}
    truth = {
        "length_height": lambda v: math.log(v["dims_lwh_m"][0] / v["dims_lwh_m"][2]),
        "width_height": lambda v: math.log(v["dims_lwh_m"][1] / v["dims_lwh_m"][2]),
    }
    for p in PARAMETERS:
        vals = np.array([descs[i].values[p] for i in idx])
        sd = np.sqrt([descs[i].variances[p] for i in idx])
        w, b, ms_, md = spreads(vals, labels)
        good = np.where(sd <= SEEN_SD, vals, np.nan)
        wr, br, _, _ = spreads(good, labels)
        ratios[p] = w / b if b > 0 else math.nan
        t_sd = f"{np.std([truth[p](vehicles[v]) for v in np.unique(labels)], ddof=1):.3f}" if p in truth else "-"
        rows.append(
            [p, f"{np.isfinite(vals).sum()}/{len(vals)}", f"{w:.3f}", f"{b:.3f}", f"{ratios[p]:.2f}"]
            + [f"{np.isfinite(good).sum()}", f"{wr:.3f}", f"{br:.3f}", f"{wr / br if br > 0 else math.nan:.2f}"]
            + [f"{ms_:.3f}", f"{md:.3f}", t_sd]
        )
    table(
        f"{name}: spread of each parameter (ln ratio), within one vehicle against between vehicles"
        f" (all images seen / only those read to sd <= {SEEN_SD})",
        ["parameter", "seen", "within", "between", "ratio", "reliable", "within", "between", "ratio"]
        + ["med|d| same", "med|d| diff", "truth sd"],
        rows,
    )
    n = len(idx)
    same = labels[:, None] == labels[None, :]
    iu = np.triu_indices(n, 1)
    cat = np.array([descs[i].category for i in idx])
    tpl = np.array([fits[i].model for i in idx])
    cat_agree = float((cat[:, None] == cat[None, :])[iu][same[iu]].mean())
    tpl_agree = float((tpl[:, None] == tpl[None, :])[iu][same[iu]].mean())
    cat_diff = float((cat[:, None] == cat[None, :])[iu][~same[iu]].mean())
    tpl_diff = float((tpl[:, None] == tpl[None, :])[iu][~same[iu]].mean())
    true_cat = np.array([vehicles[v]["category"] for v in labels])
    D = np.full((n, n), np.nan)
    for a in range(n):
        for b in range(a + 1, n):
            D[a, b] = D[b, a] = shape_distance(descs[idx[a]], descs[idx[b]])
    colour = np.array([vehicles[v]["body_colour"]["name"] for v in labels])
    auc_all = pair_auc(D, same, np.ones_like(same))
    auc_col = pair_auc(D, same, colour[:, None] == colour[None, :])
    table(
        f"{name}: agreement of two images (same vehicle / different vehicles), category right, AUC",
        ["what", "same vehicle", "different", "right (manifest)"],
        [
            ["category (shape_of)", f"{cat_agree:.1%}", f"{cat_diff:.1%}", f"{(cat == true_cat).mean():.1%}"],
            ["template that won (today)", f"{tpl_agree:.1%}", f"{tpl_diff:.1%}", f"{(tpl == true_cat).mean():.1%}"],
            ["shape_distance AUC all pairs", f"{auc_all:.3f}", "", ""],
            ["shape_distance AUC same colour", f"{auc_col:.3f}", "", ""],
        ],
    )
    med_ms = statistics.median(ms) if ms else math.nan
    print(
        f"{name}: {len(descs)} of {len(fits)} images with a shape;"
        f" shape_of median {med_ms:.0f} ms wall, max {max(ms, default=math.nan):.0f} ms;"
        f" CPU time (all threads) median {statistics.median(cpu) if cpu else math.nan:.0f} ms"
    )
    out = {
        "ratios": ratios,
        "category_agreement": cat_agree,
        "template_agreement": tpl_agree,
        "category_right": float((cat == true_cat).mean()),
        "auc": auc_all,
        "auc_same_colour": auc_col,
        "shape_ms_median": med_ms,
    }
    record(**{name: out})
    return out


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--sets", default="apollo,traffic,cycles")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--cache-dir", type=Path, default=Path("~/.cache/vmatch/fits").expanduser())
    args = ap.parse_args()
    wanted = [s.strip() for s in args.sets.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SETS]
    if bad:
        sys.exit(f"bench_shape: unknown set(s) {', '.join(bad)}; choose from {', '.join(SETS)}")
    ok = True
    for s in wanted:
        res = report_set(s, shared_data() / SETS[s], args.cache_dir, args.workers)
        ok &= all(r <= 1 / 3 for r in res["ratios"].values()) and res["category_agreement"] >= 0.9
    print("\n#26 shape must-show (every ratio <= 1/3, category agreement >= 90 %):", "met" if ok else "not met")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(run(main))
