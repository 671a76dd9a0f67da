"""Compact enrolled fits rank as well as full ones: real development galleries, side by side.

    VMATCH_SHARED_DATA=../shared/data .venv/bin/python -m bench.bench_compact_fit [--cache DIR]

Every image of the Cycles and Apollo development galleries is fitted once at its known pose
(``bench.common.fit_cases``; ``--cache`` keeps the fits). Then, per gallery, the
"full" NMD matrix ``D[target i, reference j]`` with the references as full fits
(``nmd_against_many``) and as compact fits (``engine.retrieval.compact.CompactFit``: match
albedo on the search mesh, float16, compressed; scored by ``engine.retrieval.rerank``), and:

  * ``nn`` / ``rank1 k=1`` / ``k=4``: nearest-neighbour and Hou et al.'s rank-1 rates
    (engine.evaluation.recognition_eval) with full and with compact references;
  * ``top1 agree``: share of targets whose lowest-NMD reference is the same with both;
  * ``|dNMD| med / max``: the NMD change, compact minus full (finite pairs);
  * ``KB full / compact``: ``Fit.dumps()`` against ``CompactFit.dumps()`` per image (median);
  * ``ms/target``: one target's row (its views already rendered), full against compact.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import numpy as np

from bench.common import distance_matrix, fit_cases, load_cases, nearest_neighbour_rate, parser, run, shared_data
from engine.evaluation.recognition_eval import recognition_rates
from engine.matching.match import nmd_against_many
from engine.retrieval.compact import CompactFit
from engine.retrieval.rerank import compact_nmd_many

DATA = shared_data()


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--cache", type=Path, default=None, help="folder for <set>_fits/ (Fit.dumps per image)")
    ap.add_argument("--sets", default="cycles-dev,apollo-dev")
    a = ap.parse_args()
    print(
        "| gallery | refs | nn | rank1 k=1 | rank1 k=4 | top1 agree | |dNMD| med / max | KB full / compact "
        "| ms/target |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in a.sets.split(","):
        cases = load_cases(DATA / name / "galleries")
        fits = fit_cases(cases, None if a.cache is None else a.cache / f"{name}_fits")
        labels = np.asarray([c["vehicle"] for c in cases])
        compact = [CompactFit.from_fit(f) for f in fits]
        for f in fits:  # render each target's views of every template, untimed
            nmd_against_many(f, fits, "average_texture")
        kb_full = statistics.median(len(f.dumps()) for f in fits) / 1024
        kb_comp = statistics.median(len(c.dumps()) for c in compact) / 1024
        Df, ms_f = distance_matrix(fits, "full")
        Dc, ms_c = distance_matrix(fits, "full", references=compact, score=compact_nmd_many)
        fin = np.isfinite(Df) & np.isfinite(Dc)
        dd = np.abs(Dc - Df)[fin]
        top = np.mean(
            np.nanargmin(np.where(np.isfinite(Df), Df, np.inf), 1)
            == np.nanargmin(np.where(np.isfinite(Dc), Dc, np.inf), 1)
        )
        for label, D, ms in (("full", Df, ms_f), ("compact", Dc, ms_c)):
            r = recognition_rates(D, labels, gallery_sizes=[1, 4])
            print(
                f"| {name} | {label} | {nearest_neighbour_rate(D, list(labels)):.3f} "
                f"| {r.rank1_by_gallery_size[1]:.3f} | {r.rank1_by_gallery_size[4]:.3f} | {top:.3f} "
                f"| {np.median(dd):.4f} / {dd.max():.3f} | {kb_full if label == 'full' else kb_comp:.1f} "
                f"| {ms:.1f} |"
            )


if __name__ == "__main__":
    run(main)
