"""Paint colour: the swatch each fit shows (the contract's ``paint``) against the true body colour,
and the colour cue's separation of same- from different-vehicle pairs.

    .venv/bin/python -m bench.bench_paint_colour [--sets apollo,cycles,traffic] [--workers 2] [--cache DIR]
                                                 [--true-pose] [--json OUT]

Sets (read in place from ../shared/data, never copied): ``apollo`` = apollo-dev/galleries (10
ApolloCar3D cars x 5 Cycles renders), ``cycles`` = cycles-dev/galleries (8 Kenney vehicles x 5),
``traffic`` = apollo-dev/traffic (30 cars x 5, paints by traffic frequency: white, black, grey
and silver most of them), ``pose`` = apollo-dev/pose (40 cars x 1: the swatch check only, no
pair table). engine.photometry.paint's constants were chosen on ``apollo``: judge it on the
others.
Each image is fitted as the service fits an upload with its box
(FitRecipe without template views, the manifest's box and intrinsics; pose and template
searched), and its ``paint`` (``lab``: CIELAB under D65) is compared with the manifest's
``body_colour.srgb`` (in CIELAB) by CIEDE2000 (engine.evidence.colour.delta_e2000), and its
``name`` with the manifest's colour name. ``--true-pose`` fits each image at the manifest's
pose under the template of its category instead (no search): the swatch where the fit is
right, which tells the estimator's share of the error from the fit's.

Printed: the Delta E 2000 distribution per set and over all (median, p90, max, the share
<= 10 and <= 15: #28 asks for <= 15 on >= 90 % of the images; the white/silver swatches with
L* < 50 and the black ones with L* > 50 per set), a row per vehicle (true colour,
median paint, median Delta E), the colour cue per set (ΔE2000 between the two images' paints as the cue reads them, on
the comparison scale of engine.photometry.paint, of
every pair: median for same-vehicle pairs, different-vehicle pairs and the hard ones, the
manifest's confusers and different vehicles whose true paints lie within ΔE2000 10; the AUC of
ΔE as a "different vehicle" score against all different pairs and against the hard ones, and
with the cue's lightness factor engine.evidence.colour.CUE_KL against all different pairs), and
the lightness check: white and silver cars never get a dark swatch (L* < 50), black cars never
a light one (L* > 50). Exit 1 when a must-show fails (#28's, on the apollo and cycles galleries).
Fits are cached as ``Fit.dumps`` under ``--cache`` (default: a folder in the system's temp
directory, files named by folder and image, so a cache outlives engine changes: delete it to
refit), so re-runs compare in seconds; first run ~15 min on 2 busy cores for all three sets.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.common import parser, record, run, shared_data, table
from engine.evaluation.gallery_folder import manifest_view
from engine.evidence.colour import CUE_KL, delta_e2000
from engine.photometry.paint import srgb_to_lab
from engine.templates.registry import list_templates

SETS = {
    "apollo": "apollo-dev/galleries",
    "cycles": "cycles-dev/galleries",
    "traffic": "apollo-dev/traffic",
    "pose": "apollo-dev/pose",
}
MUST_SHOW_SETS = ("apollo", "cycles")
LIGHT_NAMES = ("white", "silver")
DARK_NAMES = ("black",)


def cases(root: Path) -> list[dict]:
    man = json.loads((root / "manifest.json").read_text())
    colour = {v["vehicle_id"]: v["body_colour"] for v in man["vehicles"]}
    vehicles = {v["vehicle_id"]: v for v in man["vehicles"]}
    ids = {t.id for t in list_templates()}
    out = []
    for rec in man["images"]:
        k = rec["intrinsics"]
        out.append(
            {
                "file": str(root / rec["file"]),
                "vehicle": rec["vehicle_id"],
                "bbox": rec["bbox"],
                "K": [k["fx"], k["fy"], k["cx"], k["cy"], rec["width"], rec["height"]],
                "name": colour[rec["vehicle_id"]]["name"],
                "srgb": colour[rec["vehicle_id"]]["srgb"],
                # The template and pose --true-pose fits at (the known-pose evaluation's rule).
                "true_view": manifest_view(rec, vehicles[rec["vehicle_id"]], ids, str(root / rec["file"])),
            }
        )
    return out


def confuser_pairs(root: Path) -> set[frozenset]:
    """The manifest's confusers as vehicle pairs (a group of n gives its n(n-1)/2 pairs)."""
    man = json.loads((root / "manifest.json").read_text())
    out = set()
    for c in man.get("confusers", []):
        v = c["vehicles"]
        out |= {frozenset((a, b)) for i, a in enumerate(v) for b in v[i + 1 :]}
    return out


def auc(pos: np.ndarray, neg: np.ndarray) -> float:
    """P(a ``neg`` score > a ``pos`` score), ties half (Mann-Whitney): ΔE as a "different" score,
    ``pos`` the same-vehicle pairs. 1.0 separates perfectly, 0.5 is chance."""
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    both = np.concatenate([pos, neg])
    order = both.argsort(kind="mergesort")
    ranks = np.empty(len(both))
    ranks[order] = np.arange(1, len(both) + 1)
    for v in np.unique(both):  # average ranks of ties
        t = both == v
        ranks[t] = ranks[t].mean()
    return float((ranks[len(pos) :].sum() - len(neg) * (len(neg) + 1) / 2) / (len(pos) * len(neg)))


def separation(rows: list[dict], confusers: set[frozenset]) -> dict:
    """The colour cue on image pairs of one set: ΔE2000 between the two fits' paints as the cue
    reads them (engine.evidence.colour.paint_of: the comparison scale) for same-vehicle pairs,
    different-vehicle pairs, and the hard ones (the manifest's confusers, and different vehicles
    whose true paints lie within ΔE2000 10 of each other)."""
    lab = np.array([r["cue_lab"] for r in rows], np.float64)
    true = srgb_to_lab([r["srgb"] for r in rows])
    i, j = np.triu_indices(len(rows), 1)
    de = delta_e2000(lab[i], lab[j])
    de_cue = delta_e2000(lab[i], lab[j], CUE_KL)
    same = np.array([rows[a]["vehicle"] == rows[b]["vehicle"] for a, b in zip(i, j)])
    conf = np.array([frozenset((rows[a]["vehicle"], rows[b]["vehicle"])) in confusers for a, b in zip(i, j)])
    close = ~same & (delta_e2000(true[i], true[j]) <= 10)
    hard = ~same & (conf | close)
    return {
        "same": de[same],
        "different": de[~same],
        "hard": de[hard],
        "auc": auc(de[same], de[~same]),
        "auc_hard": auc(de[same], de[hard]),
        "auc_cue": auc(de_cue[same], de_cue[~same]),
    }


def fitted(cases: list[dict], cache: Path, workers: int, true_pose: bool = False) -> list[dict]:
    """Each case with its fit's paint: fits cached in ``cache`` (Fit.dumps) or made on every
    core by the evaluation's own pool (engine.evaluation.parallel.fit_images). ``true_pose``:
    fitted at the manifest's pose under the template of the vehicle's category (no search:
    what the estimator reads where the fit is right; cached apart, ``*_true.npz``)."""
    from engine.core.camera import Intrinsics
    from engine.evaluation.parallel import fit_images
    from engine.evidence.colour import paint_of
    from engine.matching.fit import Fit
    from engine.matching.recipe import FitRecipe

    tag = "_true" if true_pose else ""
    paths = [cache / f"{Path(c['file']).parent.name}_{Path(c['file']).stem}{tag}.npz" for c in cases]
    fits = {i: Fit.loads(p.read_bytes()) for i, p in enumerate(paths) if p.exists()}
    tasks = [
        (
            i,
            Path(c["file"]),
            {
                "bbox": c["bbox"],
                "intrinsics": Intrinsics(*c["K"]),
                **({"model": c["true_view"].model, "pose": c["true_view"].pose} if true_pose else {}),
            },
        )
        for i, c in enumerate(cases)
        if i not in fits
    ]

    def store(i: int, fit, error) -> None:
        if fit is None:
            raise SystemExit(f"{cases[i]['file']}: {error}")
        paths[i].write_bytes(fit.dumps())
        fits[i] = fit

    fit_images(tasks, "visible", FitRecipe(template_views=False), workers=workers, on_result=store)
    out = []
    for i, c in enumerate(cases):
        paint = fits[i].to_json()["paint"]
        cue_lab = paint_of(fits[i]).lab.tolist()
        out.append(
            {**c, "paint": paint["lab"], "cue_lab": cue_lab, "paint_name": paint["name"], "model": fits[i].model}
        )
    return out


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--sets", default="apollo,cycles,traffic")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--cache", type=Path, default=Path(tempfile.gettempdir()) / "vmatch-bench-paint")
    ap.add_argument(
        "--true-pose",
        action="store_true",
        help="fit at the manifest's pose and category template (the fit's share apart)",
    )
    args = ap.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    for name in args.sets.split(","):
        rows += [
            {**r, "set": name}
            for r in fitted(cases(shared_data() / SETS[name]), args.cache, args.workers, args.true_pose)
        ]
    true_lab = srgb_to_lab([r["srgb"] for r in rows])
    paint_lab = np.array([r["paint"] for r in rows], np.float64)
    de = delta_e2000(true_lab, paint_lab)
    for r, d, lab in zip(rows, de, paint_lab):
        r["de2000"], r["paint_L"] = float(d), float(lab[0])

    def dist(sel: list[dict]) -> list[str]:
        d = np.array([r["de2000"] for r in sel])
        light = [r for r in sel if r["name"] in LIGHT_NAMES]
        dark = [r for r in sel if r["name"] in DARK_NAMES]
        return [
            str(len(d)),
            f"{np.median(d):.1f}",
            f"{np.percentile(d, 90):.1f}",
            f"{d.max():.1f}",
            f"{100 * np.mean(d <= 10):.0f} %",
            f"{100 * np.mean(d <= 15):.0f} %",
            f"{sum(r['paint_L'] < 50 for r in light)}/{len(light)}",
            f"{sum(r['paint_L'] > 50 for r in dark)}/{len(dark)}",
        ]

    sets = list(dict.fromkeys(r["set"] for r in rows))
    table(
        "Delta E 2000, paint swatch vs the manifest's body colour (white/silver L* < 50, black L* > 50)",
        ["set", "images", "median", "p90", "max", "<= 10", "<= 15", "white/silver dark", "black light"],
        [[s, *dist([r for r in rows if r["set"] == s])] for s in sets] + [["all", *dist(rows)]],
    )
    per = []
    for vid in dict.fromkeys(r["vehicle"] for r in rows):
        sel = [r for r in rows if r["vehicle"] == vid]
        med = np.median([r["paint"] for r in sel], axis=0)
        names = ",".join(sorted({str(r["paint_name"]) for r in sel}))
        lab = ",".join(f"{v:.0f}" for v in srgb_to_lab(sel[0]["srgb"]))
        per.append(
            [
                vid,
                sel[0]["name"],
                lab,
                ",".join(f"{v:.0f}" for v in med),
                names,
                f"{np.median([r['de2000'] for r in sel]):.1f}",
                f"{max(r['de2000'] for r in sel):.1f}",
                f"{min(r['paint_L'] for r in sel):.0f}-{max(r['paint_L'] for r in sel):.0f}",
            ]
        )
    table(
        "Per vehicle (CIELAB; the names its swatches got; L* range of its swatches)",
        ["vehicle", "colour", "true Lab", "median paint Lab", "names", "median dE", "max dE", "paint L*"],
        per,
    )
    sep_rows, sep = [], {}
    for s in sets:
        d = separation([r for r in rows if r["set"] == s], confuser_pairs(shared_data() / SETS[s]))
        if not len(d["same"]):  # one image per vehicle (apollo-dev/pose): no same-vehicle pair
            continue
        sep[s] = d
        sep_rows.append(
            [
                s,
                f"{len(d['same'])}/{len(d['different'])}/{len(d['hard'])}",
                f"{np.median(d['same']):.1f}",
                f"{np.median(d['different']):.1f}",
                f"{np.median(d['hard']):.1f}" if len(d["hard"]) else "-",
                f"{d['auc']:.3f}",
                f"{d['auc_hard']:.3f}",
                f"{d['auc_cue']:.3f}",
            ]
        )
    if sep_rows:  # apollo-dev/pose alone has no pair of one vehicle
        table(
            "Colour cue: Delta E 2000 between two fits' paints (hard = confusers or true paints within 10)",
            [
                "set",
                "pairs same/diff/hard",
                "median same",
                "median diff",
                "median hard",
                "AUC",
                "AUC hard",
                f"AUC kL={CUE_KL:g}",
            ],
            sep_rows,
        )
    # #28's must-show is on the galleries (apollo, cycles); other sets alone when only they ran.
    judged = [r for r in rows if r["set"] in MUST_SHOW_SETS] or rows
    light = [r for r in judged if r["name"] in LIGHT_NAMES]
    dark = [r for r in judged if r["name"] in DARK_NAMES]
    light_dark = [r["file"] for r in light if r["paint_L"] < 50]
    dark_light = [r["file"] for r in dark if r["paint_L"] > 50]
    share15 = float(np.mean([r["de2000"] <= 15 for r in judged]))
    named = float(np.mean([r["paint_name"] == r["name"].replace("dark_", "") for r in rows]))
    print(f"\nnamed as the manifest names the colour (dark_grey/dark_blue as grey/blue): {100 * named:.0f} %")
    print(
        f"\nwhite/silver swatches with L* < 50: {len(light_dark)} of {len(light)}; "
        f"black swatches with L* > 50: {len(dark_light)} of {len(dark)}"
    )
    ok = share15 >= 0.9 and not light_dark and not dark_light
    print(
        f"must-show on {'+'.join(sorted({r['set'] for r in judged}))} "
        f"(dE2000 <= 15 for >= 90 %, no dark white/silver, no light black): {'PASS' if ok else 'FAIL'} "
        f"({100 * share15:.0f} % <= 15)"
    )
    record(
        separation={
            s: {
                "median_same": float(np.median(d["same"])),
                "median_different": float(np.median(d["different"])),
                "auc": d["auc"],
                "auc_cue": d["auc_cue"],
                "auc_hard": d["auc_hard"],
            }
            for s, d in sep.items()
        },
        share_le15=share15,
        named=named,
        median=float(np.median(de)),
        p90=float(np.percentile(de, 90)),
        light_dark=light_dark,
        dark_light=dark_light,
        rows=[
            {k: r[k] for k in ("set", "file", "name", "srgb", "paint", "paint_name", "de2000", "model")} for r in rows
        ],
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(run(main))
