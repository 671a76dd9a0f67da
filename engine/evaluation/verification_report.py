"""The verification report folder: ROC and reliability plots, the metric table, every pair.

``index.html`` (relative links), ``results.json`` (all numbers and every pair's NMD, fit
confidences, p_same and decision), ``table.md``, ``roc.png``, ``reliability.png``,
``nmd_hist.png`` (the ROC plot is engine.evaluation.report.plot_roc, shared with recognition).
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .decision_metrics import reliability
from .plots import METHOD_LABELS, METHOD_STYLE, _pyplot, pct, plot_roc, save_axes
from .report import figure, html_table, markdown_table, write_page


def plot_reliability(path: Path, series: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str) -> None:
    """Observed share of same pairs against mean p_same per bin (the diagonal = calibrated)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4.6))
    ax.plot([0, 1], [0, 1], color="#999", lw=0.8, ls="--", label="perfectly calibrated")
    for name, (p, same) in series.items():
        r = reliability(p, same)
        ok = r.count > 0
        colour, marker = METHOD_STYLE.get(name, (None, "o"))
        ax.plot(r.mean_p[ok], r.observed[ok], marker=marker, color=colour, label=METHOD_LABELS.get(name, name))
    ax.set_xlim(0, 1)
    save_axes(
        plt,
        fig,
        ax,
        path,
        "p_same (mean in bin)",
        "observed share of same-vehicle pairs",
        title,
        ylim=(0, 1),
        legend_loc="upper left",
        legend_size=7,
    )


def plot_nmd_histograms(path: Path, nmds: Mapping[str, np.ndarray], same: np.ndarray) -> None:
    """NMD of same and different pairs, one panel per method (log NMD axis)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, len(nmds), figsize=(3.2 * len(nmds), 3.0), squeeze=False)
    for ax, (name, d) in zip(axes[0], nmds.items()):
        ok = np.isfinite(d) & (d > 0)
        if ok.any():
            bins = np.geomspace(d[ok].min(), d[ok].max() * 1.001, 25)
            ax.hist(d[ok & same], bins=bins, alpha=0.6, color="tab:blue", label="same")
            ax.hist(d[ok & ~same], bins=bins, alpha=0.6, color="tab:red", label="different")
            ax.set_xscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("NMD")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _num(x, fmt=pct) -> str:
    return "n/a" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt(x)


def metric_rows(methods: Mapping[str, dict]) -> tuple[list[str], list[list[str]]]:
    """Head and rows of the per-method metrics table."""
    head = ["method", "AUC", "EER", "TAR@FAR 1%", "TAR@FAR 0.1%", "ECE", "decision error", "error (decided)", "unsure"]
    rows = [
        [
            m,
            _num(v["auc"], lambda x: f"{x:.3f}"),
            _num(v["eer"]),
            _num(v["tar_at_far"]["0.01"]),
            _num(v["tar_at_far"]["0.001"]),
            _num(v.get("ece"), lambda x: f"{x:.3f}"),
            _num(v.get("decision_error")),
            _num(v.get("decision_error_decided")),
            _num(v.get("unsure_fraction")),
        ]
        for m, v in methods.items()
    ]
    return head, rows


def write_verification_report(
    out_dir,
    gallery,
    result: dict,
    pairs,
    nmds: Mapping[str, np.ndarray],
    probs: Mapping[str, np.ndarray | None],
    c_ref,
    c_tgt,
    calibration,
) -> Path:
    """Write the verification report folder; return the path of its index.html."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    methods = list(nmds)
    title = f"Verification: {gallery.root.name}"
    n = result["pairs"]
    sub = (
        f"{result['n_vehicles']} vehicles, {result['n_images']} images ({result['spectrum']}), "
        f"{n['same']} same-vehicle and {n['different']} different-vehicle pairs (seed {result['seed']}), "
        f"vehicle boxes {result['boxes']}"
    )
    plot_roc(out / "roc.png", {m: (nmds[m], pairs.same) for m in methods}, f"ROC, {gallery.root.name}")
    calibrated = {m: (probs[m], pairs.same) for m in methods if probs.get(m) is not None}
    if calibrated:
        plot_reliability(out / "reliability.png", calibrated, "Reliability of p_same")
    plot_nmd_histograms(out / "nmd_hist.png", nmds, pairs.same)
    head, rows = metric_rows(result["methods"])
    cal = result["calibration"]
    names = gallery.image_names()
    ref = methods[0]
    worst = []
    if probs.get(ref) is not None:
        p = probs[ref]
        err = np.abs(p - pairs.same)
        for k in np.argsort(-err, kind="stable")[:10]:
            worst.append(
                [
                    names[pairs.ref[k]],
                    names[pairs.tgt[k]],
                    "same" if pairs.same[k] else "different",
                    f"{nmds[ref][k]:.4g}",
                    f"{c_ref[k]:.2f} / {c_tgt[k]:.2f}",
                    f"{p[k]:.3f}",
                    str(calibration.decide(p[k])[0]),
                ]
            )
    body = [
        f"<p>{html.escape(sub)}. Source: <code>{html.escape(str(gallery.root))}</code>.</p>",
        "<h2>Decision quality per method</h2>",
        (
            "<p>AUC, EER and TAR at a FAR come from the NMD alone; ECE, decision error (pairs called "
            "same or different wrongly, over all pairs; then over the decided pairs only) and the unsure "
            f"share use the calibration in force ({html.escape(cal['in_force'])}, "
            f"{html.escape(str(cal.get('data')))}, made {html.escape(str(cal.get('created_at')))}: same at "
            f"p_same &ge; {cal['thresholds']['same']}, different at &le; {cal['thresholds']['different']}). "
            f"FAR resolution: 1/{n['different']}.</p>"
        ),
        html_table(head, rows, "verification"),
        figure("roc.png", "ROC: true accept rate against false accept rate"),
        figure("reliability.png", "reliability of p_same (calibration in force)") if calibrated else "",
        figure("nmd_hist.png", "NMD of same and different pairs"),
        f"<h2>Least well explained pairs ({html.escape(ref)})</h2>",
        html_table(
            ["reference", "target", "truth", "NMD", "confidence ref / tgt", "p_same", "decision"], worst, "pairs"
        )
        if worst
        else "<p>No calibration for this method.</p>",
        (
            f"<p>Timings (s): {html.escape(json.dumps(result.get('timings_s', {})))}. All numbers: "
            "<a href='results.json'>results.json</a>.</p>"
        ),
    ]
    md = f"# {title}\n\n{sub}\n\n{markdown_table(head, rows)}\n"
    if result.get("evidence"):
        from .evidence_eval import model_line, verification_table

        eh, er = verification_table(result["evidence"])
        line = model_line(result["evidence"])
        body[4:4] = [
            "<h2>Evidence: each cue alone and fused</h2>",
            f"<p>{html.escape(line)} Same-colour pairs: different vehicles of one true paint (manifest "
            "confusers or within ΔE2000 10), none of which should be called same.</p>",
            html_table(eh, er, "evidence"),
        ]
        md += f"\n## Evidence: each cue alone and fused\n\n{line}\n\n{markdown_table(eh, er)}\n"
    write_page(out / "index.html", title, "\n".join(body))
    (out / "table.md").write_text(md, encoding="utf-8")

    def fin(x):
        return None if not np.isfinite(x) else round(float(x), 6)

    full = {k: v for k, v in result.items() if k not in ("made_calibration", "made_evidence")}
    full["experiment"] = "verification"
    full["pair_list"] = [
        {
            "reference": names[pairs.ref[k]],
            "target": names[pairs.tgt[k]],
            "same": bool(pairs.same[k]),
            "confidence": [round(float(c_ref[k]), 4), round(float(c_tgt[k]), 4)],
            "nmd": {m: fin(nmds[m][k]) for m in methods},
            "p_same": {m: fin(probs[m][k]) for m in methods if probs.get(m) is not None},
        }
        for k in range(len(pairs.ref))
    ]
    (out / "results.json").write_text(json.dumps(full, indent=1), encoding="utf-8")
    return out / "index.html"
