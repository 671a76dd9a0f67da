"""The evaluation reports' plots (matplotlib, Agg backend): NMD matrices, rank-1 against
gallery size, ROC with the FAR targets marked, CMC; the methods' labels and colours, and
percentages as the reports print them (``pct(0.6591)`` is "65.9%")."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .decision_metrics import FAR_TARGETS, auc, eer, roc_curve

METHOD_LABELS = {
    "full": "full (SH relighting, per-texel albedo)",
    "uniform_albedo": "uniform albedo (SH relighting, one albedo)",
    "average_texture": "average texture (no albedo estimation)",
    "no_illumination": "no illumination model (pose-aligned appearance)",
}
METHOD_STYLE = {
    "full": ("tab:blue", "o"),
    "uniform_albedo": ("tab:green", "s"),
    "average_texture": ("tab:orange", "^"),
    "no_illumination": ("tab:red", "v"),
}


def pct(x: float) -> str:
    """``x`` as a percentage with one decimal."""
    return f"{100 * x:.1f}%"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_similarity(path: Path, D: np.ndarray, labels: np.ndarray, vehicle_ids: Sequence[str], title: str) -> None:
    """The paper's Fig. 1.14: NMD of every gallery image (columns) relit into every probe (rows),
    images grouped by vehicle; a good matcher shows dark diagonal blocks. Grey: the probe
    itself, or no comparison (NaN or inf: the two views share too few known texels)."""
    plt = _pyplot()
    n = len(labels)
    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    vals = np.ma.masked_invalid(np.asarray(D, float))  # NaN and inf both shown grey
    finite = vals.compressed()
    vmax = float(np.percentile(finite, 98)) if finite.size else 1.0
    cmap = plt.get_cmap("viridis").with_extremes(bad="#dddddd")  # the unused diagonal in grey
    im = ax.imshow(vals, cmap=cmap, vmin=0, vmax=max(vmax, 1e-6), interpolation="nearest")
    starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
    lw = 0.8 if len(starts) <= 40 else 0.2
    for s in starts[1:]:
        ax.axhline(s - 0.5, color="white", lw=lw)
        ax.axvline(s - 0.5, color="white", lw=lw)
    centres = (starts + np.r_[starts[1:], n]) / 2 - 0.5
    names = [vehicle_ids[labels[s]] for s in starts]
    short = [v if len(v) <= 16 else v[:15] + "…" for v in names]
    every = max(1, len(starts) // 40)  # at most ~40 labels: large sets stay legible
    centres, short = centres[::every], short[::every]
    ax.set_xticks(centres, short, rotation=60, ha="right", fontsize=7)
    ax.set_yticks(centres, short, fontsize=7)
    ax.set_xlabel("gallery image (reference)")
    ax.set_ylabel("probe image (target)")
    ax.set_title(title, fontsize=10)
    fig.colorbar(im, ax=ax, label="NMD (lower = more similar)", fraction=0.046, pad=0.04)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_rate_vs_gallery_size(path: Path, series: Mapping[str, Mapping[int, float]], title: str) -> None:
    """The paper's Figs. 1.15–1.17: rank-1 recognition rate against gallery size k."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for name, rates in series.items():
        ks = sorted(int(k) for k in rates)
        colour, marker = METHOD_STYLE.get(name, (None, "o"))
        ax.plot(ks, [100 * rates[k] for k in ks], marker=marker, color=colour, label=METHOD_LABELS.get(name, name))
        ax.set_xticks(ks)
    save_axes(plt, fig, ax, path, "gallery size k (images per vehicle)", "rank-1 recognition rate (%)", title)


def plot_roc(path: Path, series: Mapping[str, tuple[np.ndarray, np.ndarray]], title: str) -> None:
    """TAR against FAR (log FAR axis from 0.1 %), one curve per method, AUC and EER in the legend."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.4))
    for name, (d, same) in series.items():
        r = roc_curve(d, same)
        colour, _ = METHOD_STYLE.get(name, (None, "o"))
        far = np.maximum(r.far, 1e-4)
        ax.step(
            far,
            100 * r.tar,
            where="post",
            color=colour,
            label=f"{METHOD_LABELS.get(name, name)}: AUC {auc(r):.3f}, EER {pct(eer(r))}",
        )
    for f in FAR_TARGETS:
        ax.axvline(f, color="#999", lw=0.7, ls=":")
    ax.set_xscale("log")
    ax.set_xlim(1e-3, 1.0)
    save_axes(
        plt,
        fig,
        ax,
        path,
        "false accept rate (different pairs called alike)",
        "true accept rate (%)",
        title,
        legend_size=7,
    )


def save_axes(
    plt,
    fig,
    ax,
    path: Path,
    xlabel: str,
    ylabel: str,
    title: str,
    ylim=(0, 102),
    legend_loc: str = "lower right",
    legend_size: int = 8,
) -> None:
    """Shared finish of the report plots: labels, y range (default the 0-100 % axis), grid,
    legend, PNG."""
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_ylim(*ylim)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=legend_size, loc=legend_loc)
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_cmc(path: Path, series: Mapping[str, Sequence[float]], title: str) -> None:
    """Cumulative match characteristic: share of probes whose vehicle is within the top r."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.0, 4.2))
    for name, cmc in series.items():
        colour, marker = METHOD_STYLE.get(name, (None, "o"))
        r = np.arange(1, len(cmc) + 1)
        ax.plot(r, 100 * np.asarray(cmc), marker=marker, color=colour, label=METHOD_LABELS.get(name, name))
        ax.set_xticks(r)
    save_axes(plt, fig, ax, path, "rank r", "recognition rate within rank r (%)", title)
