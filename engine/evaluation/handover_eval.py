"""The matching experiment of Jelača et al. (Table 1 and Fig. 4) on a handover folder.

Every method scores template x candidate pairs, then the same gated Hungarian step
(engine.handover.assignment) assigns them. Accuracy = share of templates (cam2 vehicles) given their true
cam1 vehicle (a template without a true partner counts as correct when left unmatched).
``ms_per_pair`` = (feature extraction of every crop + scoring + assignment) / pairs scored;
image decoding is left out (shared by all methods). Signature methods and 2-D correlation
score all T x C pairs in one batch, SIFT only the gated ones.

The eigenimage basis is trained on a disjoint part of the data by two-fold cross-fitting:
templates are split by parity of their index; the rows of fold A are scored with a basis trained
on the crops of fold B's vehicles (both cameras) and vice versa.
"""

from __future__ import annotations

import html
import json
import sys
import time
from pathlib import Path

import numpy as np

from engine.core.errors import InputError
from engine.handover.assignment import Gate, assign, load_handover_dir, read_crop
from engine.handover.baselines import EigenImages, correlation_2d, sift_scores
from engine.handover.signatures import (
    DEFAULT_LENGTH,
    DIRECTIONS,
    compute_signatures,
    correlation_matrix,
    vehicle_scores,
)

METHODS = ("correlation_2d", "eigenimages", "sift", "signatures_2", "signatures_4")
PAPER = {"correlation_2d": 0.84, "eigenimages": 0.90, "sift": 0.89, "signatures_2": 0.88, "signatures_4": 0.91}
# Baselines accept every gated pair: a very large "no match" cost maximises the matched count.
_BASELINE_NO_MATCH = 1e6


def _eigen_scores(ct, cc, truth_idx) -> np.ndarray:
    nT, nC = len(ct), len(cc)
    fold_t = np.arange(nT) % 2
    fold_c = np.full(nC, -1)
    for i, j in enumerate(truth_idx):
        if j >= 0:
            fold_c[j] = fold_t[i]
    rest = np.flatnonzero(fold_c < 0)
    fold_c[rest] = np.arange(len(rest)) % 2  # cam1-only vehicles: alternate
    out = np.empty((nT, nC))
    for f in (0, 1):
        train = [ct[i] for i in np.flatnonzero(fold_t != f)] + [cc[j] for j in np.flatnonzero(fold_c != f)]
        rows = np.flatnonzero(fold_t == f)
        if len(rows) == 0:
            continue
        if len(train) < 2:
            raise InputError(
                "eigenimages need at least 2 crops of other vehicles to train on; "
                "the folder is too small (leave eigenimages out with --methods)"
            )
        model = EigenImages.fit(train)
        out[rows] = model.scores([ct[i] for i in rows], cc)
    return out


def _signature_stack(crops) -> np.ndarray:
    if not crops:
        return np.zeros((0, 4, DEFAULT_LENGTH), np.float32)
    return np.stack([compute_signatures(c) for c in crops])


def evaluate_handover(
    root,
    out_dir=None,
    methods=METHODS,
    v_min_kmh: float = 40.0,
    v_max_kmh: float = 130.0,
    speed_tolerance: float = 0.3,
    progress: bool | None = None,
) -> dict:
    """Run every method on DIR; write the report to ``out_dir`` when given; return the JSON."""
    hs = load_handover_dir(root)
    gate = Gate(hs.camera_distance_m, v_min_kmh, v_max_kmh, speed_tolerance)
    ct = [read_crop(v.path) for v in hs.templates]
    cc = [read_crop(v.path) for v in hs.candidates]
    cand_index = {v.id: j for j, v in enumerate(hs.candidates)}
    truth_idx = np.array([cand_index.get(hs.truth.get(t.id) or "", -1) for t in hs.templates])
    feasible = gate.mask(
        [t.time for t in hs.templates], [t.speed_kmh for t in hs.templates], [c.time for c in hs.candidates]
    )
    nT, nC = len(ct), len(cc)
    results, extras = {}, {}
    if progress is None:
        progress = sys.stderr.isatty()
    pending = list(methods)
    # Warm caches and BLAS threads once so the first method timed does not pay for them.
    if ct and cc:
        correlation_matrix(
            np.stack([compute_signatures(c) for c in ct[:2]]), np.stack([compute_signatures(c) for c in cc[:2]])
        )
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(pending, desc="handover methods", file=sys.stderr)
    for name in pending:
        t0 = time.perf_counter()
        pairs = nT * nC
        no_match = _BASELINE_NO_MATCH
        ok = feasible
        if name == "correlation_2d":
            score = correlation_2d(ct, cc)
        elif name == "eigenimages":
            score = _eigen_scores(ct, cc, truth_idx)
        elif name == "sift":
            score, pairs = sift_scores(ct, cc, feasible)
        elif name in ("signatures_2", "signatures_4"):
            d = 2 if name == "signatures_2" else 4
            st = _signature_stack(ct)[:, :d]
            sc = _signature_stack(cc)[:, :d]
            r = correlation_matrix(st, sc)
            ps = vehicle_scores(r)
            score, ok, no_match = ps.score, feasible & ~ps.different, 0.0
            if d == 4:
                extras["per_direction"] = r
        else:
            raise ValueError(f"unknown method {name!r}")
        res = assign(score, ok, no_match_cost=no_match)
        elapsed = time.perf_counter() - t0
        got = np.full(nT, -1)
        for i, j, _ in res.pairs:
            got[i] = j
        correct = int((got == truth_idx).sum())
        results[name] = {
            "accuracy": round(correct / max(nT, 1), 4),
            "ms_per_pair": round(1e3 * elapsed / max(pairs, 1), 5),
            "correct": correct,
            "templates": nT,
            "pairs_scored": int(pairs),
            "total_ms": round(1e3 * elapsed, 2),
            "unmatched": len(res.unmatched),
            "paper_accuracy": PAPER.get(name),
        }
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    out = {
        "methods": {k: {"accuracy": v["accuracy"], "ms_per_pair": v["ms_per_pair"]} for k, v in results.items()},
        "details": results,
        "dataset": {
            "dir": str(hs.root),
            "templates": nT,
            "candidates": nC,
            "with_true_partner": int((truth_idx >= 0).sum()),
            "gated_pairs": int(feasible.sum()),
            "true_pair_inside_gate": int(sum(feasible[i, j] for i, j in enumerate(truth_idx) if j >= 0)),
            "gate": {
                "camera_distance_m": gate.camera_distance_m,
                "v_min_kmh": v_min_kmh,
                "v_max_kmh": v_max_kmh,
                "speed_tolerance": speed_tolerance,
            },
        },
    }
    if out_dir is not None:
        write_report(Path(out_dir), out, extras.get("per_direction"), truth_idx, feasible)
        out["report_dir"] = str(out_dir)
    return out


def write_report(out: Path, result: dict, per_direction, truth_idx, feasible) -> None:
    """results.json, table.md, table.html, timing.json and (with signatures_4) fig4_correlations.png."""
    out.mkdir(parents=True, exist_ok=True)
    det = result["details"]
    (out / "results.json").write_text(json.dumps(result, indent=2))
    (out / "timing.json").write_text(
        json.dumps(
            {
                k: {"ms_per_pair": v["ms_per_pair"], "total_ms": v["total_ms"], "pairs_scored": v["pairs_scored"]}
                for k, v in det.items()
            },
            indent=2,
        )
    )
    ds = result["dataset"]
    head = ["method", "accuracy", "correct", "paper", "ms per pair", "pairs scored"]
    rows = [
        [
            k,
            f"{v['accuracy']:.1%}",
            f"{v['correct']}/{v['templates']}",
            "" if v["paper_accuracy"] is None else f"{v['paper_accuracy']:.0%}",
            f"{v['ms_per_pair']:.4f}",
            str(v["pairs_scored"]),
        ]
        for k, v in det.items()
    ]
    md = [
        f"# Handover matching ({ds['templates']} templates, {ds['candidates']} candidates)",
        "",
        f"Gate: {ds['gate']}; gated pairs {ds['gated_pairs']}; true pair inside the gate "
        f"{ds['true_pair_inside_gate']}/{ds['with_true_partner']}.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    md += ["| " + " | ".join(r) + " |" for r in rows]
    (out / "table.md").write_text("\n".join(md) + "\n")
    cells = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows)
    (out / "table.html").write_text(
        "<!doctype html><meta charset='utf-8'><title>Handover matching</title>"
        f"<h1>Handover matching</h1><p>{html.escape(str(ds))}</p><table border='1'>"
        "<tr>" + "".join(f"<th>{h}</th>" for h in head) + f"</tr>{cells}</table>"
        "<p><img src='fig4_correlations.png' alt='per-direction correlations'></p>\n"
    )
    if per_direction is not None:
        _plot_fig4(out / "fig4_correlations.png", per_direction, truth_idx, feasible)


def _plot_fig4(path: Path, r: np.ndarray, truth_idx, feasible) -> None:
    """The paper's Fig. 4: per-direction correlations of same and different (gated) pairs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    nT, nC, _ = r.shape
    same = np.zeros((nT, nC), bool)
    for i, j in enumerate(truth_idx):
        if j >= 0:
            same[i, j] = True
    diff = feasible & ~same
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    for ax, (a, b) in zip(axes, ((0, 1), (2, 3))):
        ax.scatter(r[diff][:, a], r[diff][:, b], s=6, c="tab:red", alpha=0.35, label="different (gated)")
        ax.scatter(r[same][:, a], r[same][:, b], s=9, c="tab:blue", alpha=0.8, label="same vehicle")
        ax.set_xlabel(f"{DIRECTIONS[a]} correlation")
        ax.set_ylabel(f"{DIRECTIONS[b]} correlation")
        ax.set_xlim(-1, 1)
        ax.set_ylim(-1, 1)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    fig.suptitle("Per-direction signature correlations (Jelača et al., Fig. 4)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
