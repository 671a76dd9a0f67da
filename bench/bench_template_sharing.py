"""Recognition when both images of a comparison share a template: the schemes side by side.

    .venv/bin/python -m bench.bench_template_sharing [--data ../shared/data] [--sets apollo,cycles]

Today every image is fitted with the template its own search chooses, and a comparison relights
the reference's template into the target: two images of one car fitted as "compact" and "suv"
compare texel maps of two different shapes. Here every gallery image (apollo-dev and cycles-dev
galleries, located, no boxes) is fitted once per template (pose searched for that template
alone, ``fit_image(model=...)``), and the full method's rank-1 at gallery size 1 is printed for:

* ``own choice``: each image's own search (what the service does);
* ``all as T``: every image fitted with template T;
* ``mean over car templates``: the NMD of each pair averaged over compact, sedan, suv and
  pickup (the shape left uncertain and averaged out);
* ``joint choice``: per pair the template that costs both images least (sum of each image's
  ln(cost / its best cost));
* ``gallery's template``: the probe compared under the template its gallery image chose;
* ``template views (built)``: what the service and ``vmatch evaluate`` now do
  (engine.matching.template_views): each image's own search, then per car template its own box
  inside the box that search ran in and a pose search there; the NMD averaged over the four.
  Printed with the median seconds the views add to a fit.

About 8 minutes a set here (5 fits an image; the own-choice and built fits come from the
evaluation's fit cache, ``--cache-dir``). ``--quick``: only the own choice and the built scheme.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from bench.common import parser, run, shared_data
from engine.core.imageio import read_image
from engine.evaluation.fit_cache import FitCache
from engine.evaluation.gallery_folder import load_galleries
from engine.evaluation.rates import recognition_rates
from engine.evaluation.recognition_eval import distance_matrix, engine_distances, fit_gallery
from engine.matching.fit import fit_image
from engine.templates.registry import CATEGORIES

CARS = ("compact", "sedan", "suv", "pickup")


def schemes(root: Path, cache: FitCache, quick: bool = False) -> dict[str, float]:
    g = load_galleries(root)
    labels = np.asarray(g.labels)
    n = g.n_images

    def rank1(M):
        return recognition_rates(M, labels, [1]).rank1_by_gallery_size[1]

    built = fit_gallery(g, cache, boxes={}).fits  # the default recipe: template views on
    # Each image's own search is the built fit without its views (one search, not two).
    own = [None if f is None else f.without_views() for f in built]
    out = {
        "own choice": rank1(distance_matrix(n, engine_distances(own, "full"))),
        "template views (built)": rank1(distance_matrix(n, engine_distances(built, "full"))),
        "views: seconds a fit, median": float(
            np.median([f.timings_ms.get("views", np.nan) for f in built if f is not None])
        )
        / 1e3,
    }
    if quick:
        return out
    images = [read_image(p) for p in g.paths]
    fits = {t: [fit_image(im, g.spectrum, model=t) for im in images] for t in CATEGORIES}
    D = {t: distance_matrix(n, engine_distances(fits[t], "full")) for t in CATEGORIES}
    cost = np.array([[fits[t][i].model_scores[t] for t in CATEGORIES] for i in range(n)])
    rel = np.log(cost / cost.min(1, keepdims=True))
    choice = rel.argmin(1)
    joint = np.array([[D[CATEGORIES[int(np.argmin(rel[i] + rel[j]))]][i, j] for j in range(n)] for i in range(n)])
    gallery_t = np.array([[D[CATEGORIES[choice[j]]][i, j] for j in range(n)] for i in range(n)])

    out.update({f"all as {t}": rank1(D[t]) for t in CATEGORIES})
    out["mean over car templates"] = rank1(np.mean([D[t] for t in CARS], 0))
    out["joint choice"] = rank1(joint)
    out["gallery's template"] = rank1(gallery_t)
    return out


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--data", default=str(shared_data()))
    ap.add_argument("--sets", default="apollo,cycles")
    ap.add_argument("--quick", action="store_true", help="only the own choice and the built template views")
    ap.add_argument(
        "--cache-dir", default=os.environ.get("VMATCH_CACHE_DIR") or str(Path("~/.cache/vmatch/fits").expanduser())
    )
    a = ap.parse_args()
    cache = FitCache(a.cache_dir)
    dirs = {"apollo": Path(a.data) / "apollo-dev" / "galleries", "cycles": Path(a.data) / "cycles-dev" / "galleries"}
    results = {s: schemes(dirs[s], cache, a.quick) for s in a.sets.split(",")}
    print("full method, rank-1 at gallery size 1, vehicles located (no boxes)")
    print(f"{'scheme':>26} " + " ".join(f"{s + '-dev':>11}" for s in results))
    for k in next(iter(results.values())):
        if k.startswith("views:"):
            print(f"{k:>26} " + " ".join(f"{r[k]:10.2f} " for r in results.values()))
        else:
            print(f"{k:>26} " + " ".join(f"{100 * r[k]:10.1f}%" for r in results.values()))


if __name__ == "__main__":
    run(main)
