"""Matching methods side by side on the Cycles development galleries, with KNOWN poses.

    .venv/bin/python -m bench.bench_methods_cycles [--data ../shared/data/cycles-dev/galleries]
                                                   [--compare rerendered] [--cache DIR]

Every image of ``galleries/manifest.json`` is fitted with the template of its vehicle's
category (``vehicles[].category``: sedan, compact, pickup, suv, truck) at its true pose
(``images[].pose``: R, t, vehicle frame -> OpenCV camera, as our Pose) and intrinsics
(``images[].intrinsics``: fx, fy, cx, cy) - so only the albedo / lighting / matching stages
are measured, not the pose search. Then ``D[i, j]`` = NMD of image j (reference) relit into
image i (target), for each method, and printed side by side:

  * ``nn``: nearest-neighbour rate - share of images whose lowest-NMD other image shows the
    same vehicle;
  * ``rank1 k=1`` / ``k=4``: Hou et al.'s rank-1 (engine.evaluation.recognition_eval,
    averaged over every gallery choice of 1 or 4 images per vehicle);
  * ``ms/target``: median time of one ``nmd_against_many`` (one target vs the 39 others;
    each target's views of the other templates are rendered beforehand, so this is scoring).

The last row, ``full pattern``, is ``full`` without its colour term (``colour_weight=0``).

``--cache DIR`` keeps the fits (``Fit.dumps``) between runs; they are invalidated by hand.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from bench.common import distance_matrix, fit_cases, load_cases, nearest_neighbour_rate, parser, run, shared_data
from engine.evaluation.recognition_eval import recognition_rates
from engine.matching.match import COMPARE, METHODS, nmd_against_many

DEFAULT_DATA = shared_data() / "cycles-dev" / "galleries"


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--compare", choices=COMPARE, default="rerendered")
    ap.add_argument("--cache", type=Path, default=None)
    a = ap.parse_args()
    cases = load_cases(a.data)
    t0 = time.perf_counter()
    fits = fit_cases(cases, a.cache)
    labels = [c["vehicle"] for c in cases]
    print(
        f"{len(fits)} images, {len(set(labels))} vehicles, known poses; fitted in "
        f"{time.perf_counter() - t0:.1f} s; compare = {a.compare}"
    )
    print(f"{'method':>16} {'nn':>6} {'rank1 k=1':>10} {'rank1 k=4':>10} {'ms/target':>10}")
    for f in fits:  # render (and cache on each target) its views of every template, untimed
        nmd_against_many(f, fits, "average_texture", a.compare)
    rows = [(m, m, {}) for m in METHODS] + [("full pattern", "full", {"colour_weight": 0.0})]
    for name, method, options in rows:
        D, ms = distance_matrix(fits, method, a.compare, **options)
        r = recognition_rates(D, np.asarray(labels), gallery_sizes=[1, 4])
        print(
            f"{name:>16} {nearest_neighbour_rate(D, labels):6.3f} {r.rank1_by_gallery_size[1]:10.3f} "
            f"{r.rank1_by_gallery_size[4]:10.3f} {ms:10.1f}"
        )


if __name__ == "__main__":
    run(main)
