"""Matching methods side by side on the Cycles development galleries, with KNOWN poses.

    .venv/bin/python bench/bench_methods_cycles.py [--data ../shared/data/cycles-dev/galleries]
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

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.core.camera import Intrinsics, Pose  # noqa: E402
from engine.core.imageio import read_image  # noqa: E402
from engine.evaluation.recognition_eval import recognition_rates  # noqa: E402
from engine.matching.fit import Fit, fit_image  # noqa: E402
from engine.matching.match import COMPARE, METHODS, nmd_against_many  # noqa: E402
from engine.templates.registry import get_template  # noqa: E402

DEFAULT_DATA = ROOT.parent / "shared" / "data" / "cycles-dev" / "galleries"


def load_cases(root: Path, limit_per_vehicle: int | None = None) -> list[dict]:
    """(file, vehicle, template id, Pose, intrinsics fx/fy/cx/cy) per manifest image."""
    man = json.loads((root / "manifest.json").read_text())
    category = {v["vehicle_id"]: v["category"] for v in man["vehicles"]}
    cases, seen = [], {}
    for rec in man["images"]:
        vid = rec["vehicle_id"]
        seen[vid] = seen.get(vid, 0) + 1
        if limit_per_vehicle is not None and seen[vid] > limit_per_vehicle:
            continue
        k = rec["intrinsics"]
        cases.append({"file": root / rec["file"], "vehicle": vid, "model": category[vid],
                      "pose": Pose(np.array(rec["pose"]["R"], float), np.array(rec["pose"]["t"], float)),
                      "K": Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], rec["width"], rec["height"])})
    return cases


def fit_cases(cases: list[dict], cache: Path | None = None) -> list[Fit]:
    fits = []
    for c in cases:
        path = None if cache is None else cache / (Path(c["file"]).stem + ".npz")
        if path is not None and path.exists():
            fits.append(Fit.loads(path.read_bytes(), template=get_template(c["model"])))
            continue
        img = read_image(c["file"], "visible")
        f = fit_image(img, "visible", intrinsics=c["K"], model=c["model"], pose=c["pose"])
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(f.dumps())
        fits.append(f)
    return fits


def distance_matrix(fits: list[Fit], method: str, compare: str = "rerendered", references=None, score=None,
                    **options) -> tuple[np.ndarray, float]:
    """D[target i, reference j] (diagonal NaN) and the median ms of one target's row;
    ``references`` (default: the fits) in another form, scored by ``score(target, refs)``."""
    n = len(fits)
    refs = fits if references is None else references
    score = score or (lambda t, r: nmd_against_many(t, r, method, compare, **options))
    D = np.full((n, n), np.nan)
    times = []
    for i in range(n):
        js = [j for j in range(n) if j != i]
        t0 = time.perf_counter()
        D[i, js] = score(fits[i], [refs[j] for j in js])
        times.append(1e3 * (time.perf_counter() - t0))
    return D, statistics.median(times)


def nearest_neighbour_rate(D: np.ndarray, labels: list[str]) -> float:
    """Share of rows whose lowest off-diagonal entry has the row's label (inf/NaN never win)."""
    D = np.where(np.isfinite(D), D, np.inf)
    np.fill_diagonal(D, np.inf)
    lab = np.asarray(labels)
    return float(np.mean(lab[np.argmin(D, axis=1)] == lab))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DATA)
    ap.add_argument("--compare", choices=COMPARE, default="rerendered")
    ap.add_argument("--cache", type=Path, default=None)
    a = ap.parse_args()
    cases = load_cases(a.data)
    t0 = time.perf_counter()
    fits = fit_cases(cases, a.cache)
    labels = [c["vehicle"] for c in cases]
    print(f"{len(fits)} images, {len(set(labels))} vehicles, known poses; fitted in "
          f"{time.perf_counter() - t0:.1f} s; compare = {a.compare}")
    print(f"{'method':>16} {'nn':>6} {'rank1 k=1':>10} {'rank1 k=4':>10} {'ms/target':>10}")
    for f in fits:  # render (and cache on each target) its views of every template, untimed
        nmd_against_many(f, fits, "average_texture", a.compare)
    rows = [(m, m, {}) for m in METHODS] + [("full pattern", "full", {"colour_weight": 0.0})]
    for name, method, options in rows:
        D, ms = distance_matrix(fits, method, a.compare, **options)
        r = recognition_rates(D, np.asarray(labels), gallery_sizes=[1, 4])
        print(f"{name:>16} {nearest_neighbour_rate(D, labels):6.3f} {r.rank1_by_gallery_size[1]:10.3f} "
              f"{r.rank1_by_gallery_size[4]:10.3f} {ms:10.1f}")


if __name__ == "__main__":
    main()
