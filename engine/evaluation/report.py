"""Report folders of the experiments: matplotlib (Agg) plots and one static HTML page.

A report folder holds ``index.html`` (relative links only, so it opens from disk or from the
``/reports/{name}/`` route), ``results.json`` with every number, ``table.md`` and PNG plots.
"""

from __future__ import annotations

import html
import json
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .decision_metrics import matrix_pairs
from .plots import METHOD_LABELS, pct, plot_cmc, plot_rate_vs_gallery_size, plot_roc, plot_similarity
from .rates import comparable_fraction, nan_as_inf

_CSS = """body{font-family:system-ui,sans-serif;margin:2em auto;max-width:1100px;color:#222}
table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.3em .6em;text-align:left}
th{background:#eee}td.num{text-align:right}figure{display:inline-block;margin:.5em}
figure img{max-width:520px;border:1px solid #ddd}figcaption{font-size:.9em;color:#555}
.thumbs img{height:72px;margin:2px;border:1px solid #ccc}code{background:#f4f4f4;padding:0 .2em}"""


def _numeric(text: str) -> bool:
    try:
        float(text.rstrip("%"))
        return True
    except ValueError:
        return False


def html_table(head: Sequence[str], rows: Sequence[Sequence[str]], cls: str = "") -> str:
    """A table; numeric cells (numbers, percentages, inf) are right-aligned."""
    cells = "".join(
        "<tr>"
        + "".join(
            f"<td class='num'>{html.escape(str(c))}</td>" if _numeric(str(c)) else f"<td>{html.escape(str(c))}</td>"
            for c in r
        )
        + "</tr>"
        for r in rows
    )
    attr = f" class='{cls}'" if cls else ""
    return f"<table{attr}><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + f"</tr>{cells}</table>"


def markdown_table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in r) + " |" for r in rows])


def figure(src: str, caption: str) -> str:
    """An HTML figure linking its image, with a caption."""
    return (
        f"<figure><a href='{html.escape(src)}'><img src='{html.escape(src)}' alt='{html.escape(caption)}'>"
        f"</a><figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def write_page(path: Path, title: str, body: str) -> None:
    """Write one self-contained HTML page."""
    path.write_text(
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{_CSS}</style></head><body><h1>{html.escape(title)}</h1>\n{body}\n"
        "</body></html>\n",
        encoding="utf-8",
    )


def _thumbnails(out: Path, gallery) -> str:
    """One small JPEG per vehicle (its first image) under thumbs/, as an HTML strip."""
    import cv2

    (out / "thumbs").mkdir(exist_ok=True)
    parts = []
    for v, vid in enumerate(gallery.vehicle_ids):
        src = gallery.paths[int(np.flatnonzero(gallery.labels == v)[0])]
        img = cv2.imread(str(src), cv2.IMREAD_COLOR)
        if img is None:
            continue
        s = 96 / img.shape[0]
        name = f"thumbs/{v:03d}.jpg"
        cv2.imwrite(str(out / name), cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA))
        parts.append(f"<img src='{name}' alt='{html.escape(vid)}' title='{html.escape(vid)}'>")
    return "<p class='thumbs'>" + "".join(parts) + "</p>"


def write_recognition_report(
    out_dir, gallery, result: dict, matrices: Mapping[str, np.ndarray], rates: Mapping, fits: Sequence | None = None
) -> Path:
    """Write the recognition report folder; return the path of its index.html. Phases: the
    plots, the tables (rates, per vehicle, hardest probes), index.html, table.md, results.json."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    methods = list(matrices)
    title = f"Recognition: {gallery.root.name}"
    sub = (
        f"{result['n_vehicles']} vehicles, {result['n_images']} images ({result['spectrum']}), "
        f"gallery sizes 1–{max(1, result['images_per_vehicle'] - 1)}"
        + (
            ", known poses (manifest; no pose search)"
            if result.get("poses") == "known"
            else f", vehicle boxes {result['boxes']}"
            if result.get("boxes")
            else ""
        )
    )
    pngs = _recognition_plots(out, gallery, result, matrices, rates)
    head, rows = _rates_table(result, matrices, rates)
    vrows = [[vid] + [pct(rates[m].vehicle_rank1_k1[v]) for m in methods] for v, vid in enumerate(gallery.vehicle_ids)]
    hard = _hardest_probes(gallery, matrices[methods[0]], rates[methods[0]])
    body = _recognition_body(out, gallery, result, methods, sub, pngs, (head, rows), vrows, hard)
    md = [f"# {title}", "", sub, "", markdown_table(head, rows), "", markdown_table(["vehicle"] + methods, vrows)]
    if result.get("evidence"):
        body[4:4], md[5:5] = _evidence_section(result["evidence"])
    write_page(out / "index.html", title, "\n".join(body))
    (out / "table.md").write_text("\n".join(md) + "\n", encoding="utf-8")
    full = _recognition_results(gallery, result, matrices, rates, fits)
    (out / "results.json").write_text(json.dumps(full, indent=1), encoding="utf-8")
    return out / "index.html"


def _evidence_section(ev: dict) -> tuple[list[str], list[str]]:
    """The evidence ablation (engine.evaluation.evidence_eval) as HTML and Markdown parts."""
    from .evidence_eval import model_line, recognition_table

    head, rows = recognition_table(ev)
    line = model_line(ev)
    html_part = [
        "<h2>Evidence: each cue alone and fused (gallery model)</h2>",
        f"<p>{html.escape(line)} A gallery of k images is one vehicle: its best view's NMD, its nearest "
        "member's paint, its median shape distance.</p>",
        html_table(head, rows, "evidence"),
    ]
    return html_part, [
        "## Evidence: each cue alone and fused (gallery model)",
        "",
        line,
        "",
        markdown_table(head, rows),
        "",
    ]


def _recognition_plots(out: Path, gallery, result: dict, matrices: Mapping, rates: Mapping) -> dict[str, str]:
    """The similarity matrices, rate against gallery size, CMC and ROC plots; {method: matrix png}."""
    methods = list(matrices)
    pngs = {}
    for m in methods:
        pngs[m] = f"similarity_{m}.png"
        plot_similarity(
            out / pngs[m], matrices[m], gallery.labels, gallery.vehicle_ids, f"NMD matrix, {METHOD_LABELS.get(m, m)}"
        )
    plot_rate_vs_gallery_size(
        out / "recognition_vs_gallery_size.png",
        {m: rates[m].rank1_by_gallery_size for m in methods},
        "Rank-1 rate against gallery size\n"
        f"{result['n_vehicles']} vehicles, {result['n_images']} images"
        + (", known poses" if result.get("poses") == "known" else ""),
    )
    plot_cmc(out / "cmc_k1.png", {m: rates[m].cmc_k1 for m in methods}, "CMC at gallery size 1")
    plot_roc(
        out / "roc.png",
        {m: matrix_pairs(matrices[m], gallery.labels) for m in methods},
        "ROC of every (probe, gallery image) pair",
    )
    return pngs


def _rates_table(result: dict, matrices: Mapping, rates: Mapping) -> tuple[list, list]:
    """Head and rows of the rates table: rank-1 per k, CMC, mAP, AUC, EER, TAR, comparable pairs."""
    methods = list(matrices)
    ks = sorted(next(iter(rates.values())).rank1_by_gallery_size)
    head = (
        ["method"]
        + [f"k={k}" for k in ks]
        + [f"rank-{r} (k=1)" for r in range(1, len(rates[methods[0]].cmc_k1) + 1)]
        + ["mAP", "AUC", "EER", "TAR@FAR 1%", "comparable pairs"]
    )
    mj = result["methods"]
    rows = [
        [m]
        + [pct(rates[m].rank1_by_gallery_size[k]) for k in ks]
        + [pct(x) for x in rates[m].cmc_k1]
        + (
            [pct(mj[m]["map"]), f"{mj[m]['auc']:.3f}", pct(mj[m]["eer"]), pct(mj[m]["tar_at_far"]["0.01"])]
            if "map" in mj.get(m, {})
            else ["n/a"] * 4
        )
        + [pct(comparable_fraction(matrices[m]))]
        for m in methods
    ]
    return head, rows


def _hardest_probes(gallery, D: np.ndarray, rate, n: int = 10) -> list[list]:
    """The ``n`` probes of lowest rank-1 rate (one method's ``D`` and rates): each with its best
    own NMD and the rival vehicle's image closest to it."""
    names = gallery.image_names()
    hard = []
    for i in np.argsort(rate.probe_rank1_k1, kind="stable")[:n]:
        rivals = np.flatnonzero(gallery.labels != gallery.labels[i])
        row = nan_as_inf(D[i, rivals])
        own = nan_as_inf(D[i, (gallery.labels == gallery.labels[i]) & (np.arange(len(names)) != i)])
        j = rivals[int(np.argmin(row))]
        hard.append([names[i], pct(rate.probe_rank1_k1[i]), f"{own.min():.4g}", names[j], f"{row.min():.4g}"])
    return hard


def _recognition_body(
    out: Path, gallery, result: dict, methods: list, sub: str, pngs: dict, table: tuple, vrows: list, hard: list
) -> list[str]:
    """index.html's sections, in order."""
    head, rows = table
    ref = methods[0]
    failed = result.get("failed_fits") or {}
    pc = result.get("pose_check")
    pose_line = (
        ""
        if not pc
        else (
            f"<p>Pose search against the manifest's ground truth: model right in {pc['model_right']}/{pc['images']} "
            f"images, azimuth error median {pc['azimuth_error_median_deg']}°, within 20° in "
            f"{pct(pc['azimuth_within_20_deg'])} (rerun with <code>--known-poses</code> for the matching alone).</p>"
        )
    )
    fig_names = [m for m in ("full", "no_illumination") if m in methods] + [
        m for m in methods if m not in ("full", "no_illumination")
    ]
    body = [
        f"<p>{html.escape(sub)}. Source: <code>{html.escape(str(gallery.root))}</code>.</p>",
        _thumbnails(out, gallery),
        "<h2>Recognition rates</h2>",
        "<p>Every image is the probe once; each vehicle's gallery holds k of its images (never the probe) "
        "and scores its best NMD; rates are averaged exactly over every choice of galleries. "
        "Comparable pairs: the share of image pairs a method could compare at all (the rest had a "
        "failed fit or too few shared known texels, and never win).</p>",
        html_table(head, rows, "rates"),
        pose_line,
        figure("recognition_vs_gallery_size.png", "rank-1 rate against gallery size (Hou et al. Figs. 1.15–1.17)"),
        figure("cmc_k1.png", "CMC at gallery size 1"),
        figure("roc.png", "ROC of every (probe, gallery image) pair: mAP, AUC and EER in the table"),
        "<h2>Similarity matrices (Fig. 1.14)</h2>",
        "<p>Rows: probes (targets); columns: gallery images (references), grouped by vehicle; dark = "
        "similar. Grey: the probe itself, or no comparison possible (too few shared known texels).</p>",
        "".join(figure(pngs[m], f"NMD, {METHOD_LABELS.get(m, m)}") for m in fig_names),
        "<h2>Per vehicle, rank-1 at k=1</h2>",
        html_table(["vehicle"] + methods, vrows, "vehicles"),
        f"<h2>Hardest probes ({html.escape(ref)})</h2>",
        html_table(["probe", "rank-1 (k=1)", "best own NMD", "closest rival image", "rival NMD"], hard, "hard"),
    ]
    if failed:
        body += [
            "<h2>Images the fit could not use</h2>",
            html_table(["image", "reason"], [[k, v] for k, v in failed.items()], "failed"),
        ]
    t = result.get("timings_s", {})
    body.append(
        f"<p>Timings (s): {html.escape(json.dumps(t))}. All numbers: <a href='results.json'>results.json</a>.</p>"
    )
    return body


def _recognition_results(gallery, result: dict, matrices: Mapping, rates: Mapping, fits: Sequence | None) -> dict:
    """results.json: the result plus the images, labels, per-vehicle and per-probe rates, the
    matrices (null where not finite) and the fits' JSON."""
    methods = list(matrices)
    names = gallery.image_names()
    full = {
        **result,
        "experiment": "recognition",
        "images": names,
        "vehicle_ids": list(gallery.vehicle_ids),
        "labels": gallery.labels.tolist(),
        "per_vehicle_rank1_k1": {
            m: dict(zip(gallery.vehicle_ids, rates[m].vehicle_rank1_k1.tolist())) for m in methods
        },
        "per_probe_rank1_k1": {m: dict(zip(names, rates[m].probe_rank1_k1.tolist())) for m in methods},
        "nmd": {m: [[None if not np.isfinite(x) else float(x) for x in row] for row in matrices[m]] for m in methods},
    }
    if fits is not None:
        full["fits"] = {n: (None if f is None else f.to_json()) for n, f in zip(names, fits)}
    return full
