"""Benchmark of the recognition experiment's costs, measured side by side in one run.

    .venv/bin/python -m bench.bench_evaluation [--data DIR] [--images 6] [--known-pose] [--repeat 3]

Tables (medians):
  1. fit per image: the pipeline (cold) against a fit-cache hit (``FitCache.get_fit``);
  2. NMD per pair, per method: batched ``nmd_against_many`` against a ``match_fits`` loop;
  3. the protocol's rates: the exact closed form against Monte-Carlo sampling of galleries
     (time and largest error of the sampled rates).
The data is the synthetic paper set (engine.sim.galleries, generated once into ``--data``).
``--known-pose`` fits with the manifest's model and pose (no pose search).
"""

from __future__ import annotations

import hashlib
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.common import median_ms, parser, run, table
from engine.core.imageio import read_image
from engine.evaluation import recognition_eval as rec
from engine.matching import match as engine_match
from engine.matching.fit import fit_image
from engine.sim.galleries import simulate_gallery_set


def monte_carlo_rank1(D: np.ndarray, labels: np.ndarray, k: int, draws: int, rng) -> float:
    """The usual sampled protocol: per probe, ``draws`` random galleries of k per vehicle."""
    D = np.where(np.isnan(D), np.inf, D)
    vehicles = np.unique(labels)
    members = {v: np.flatnonzero(labels == v) for v in vehicles}
    hits = 0
    for i in range(len(labels)):
        pools = [members[v][members[v] != i] for v in vehicles]
        own_pos = int(np.flatnonzero(vehicles == labels[i])[0])
        for _ in range(draws):
            scores = np.array([D[i, rng.choice(p, k, replace=False)].min() for p in pools])
            own = scores[own_pos]
            hits += bool(np.isfinite(own) and (np.delete(scores, own_pos) > own).all())
    return hits / (len(labels) * draws)


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--data", default=str(Path(tempfile.gettempdir()) / "vmatch-bench-galleries"))
    ap.add_argument("--images", type=int, default=6)
    ap.add_argument("--known-pose", action="store_true")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--fits", type=int, default=6, help="images timed in table 1")
    a = ap.parse_args()

    root = simulate_gallery_set(a.data, images_per_vehicle=a.images)
    g = rec.load_galleries(root)
    truth = {r["file"]: (r["template"], r["pose"]) for r in json.loads((root / "manifest.json").read_text())["images"]}
    names = g.image_names()

    def fit_one(i):
        img = read_image(g.paths[i], g.spectrum)
        if a.known_pose:
            model, pose = truth[names[i]]
            return fit_image(img, g.spectrum, model=model, pose=pose)
        return fit_image(img, g.spectrum)

    # 1. fit: cold pipeline against a cache hit.
    with tempfile.TemporaryDirectory() as tmp:
        cache = rec.FitCache(tmp)
        cold, hit = [], []
        for i in range(min(a.fits, g.n_images)):
            t0 = time.perf_counter()
            f = fit_one(i)
            cold.append(1e3 * (time.perf_counter() - t0))
            key = cache.key(g.paths[i].read_bytes(), g.spectrum)
            cache.put_fit(key, f)
            hit.append(median_ms(lambda: cache.get_fit(key), a.repeat))
    c, h = statistics.median(cold), statistics.median(hit)
    table(
        f"1. fit per image ({'known pose' if a.known_pose else 'pose search'}; {len(cold)} images)",
        ["path", "median ms", "ratio"],
        [["fit_image (cold)", f"{c:.1f}", "1.0"], ["FitCache hit", f"{h:.2f}", f"{c / h:.0f}x faster"]],
    )

    # 2. NMD per pair, every image fitted once.
    fits = [fit_one(i) for i in range(g.n_images)]
    rows, matrices = [], {}
    target, refs = fits[0], fits[1:]
    for m in rec.METHODS:
        engine_match.nmd_against_many(target, refs, m)  # warm the target's view caches once
        b = median_ms(lambda: engine_match.nmd_against_many(target, refs, m), a.repeat) / len(refs)
        s = median_ms(lambda: [engine_match.match_fits(r, target, m) for r in refs], 1) / len(refs)
        rows.append([m, f"{b:.3f}", f"{s:.3f}", f"{s / b:.1f}x"])
        t0 = time.perf_counter()
        matrices[m] = rec.distance_matrix(g.n_images, rec.engine_distances(fits, m))
        rows[-1].append(f"{time.perf_counter() - t0:.2f}")
    table(
        f"2. NMD per pair ({len(refs)} references per target)",
        ["method", "batched ms/pair", "match_fits ms/pair", "ratio", f"whole {g.n_images}x{g.n_images} s"],
        rows,
    )

    # 3. protocol: exact against sampled.
    rng = np.random.default_rng(0)
    rows = []
    for m in ("full", "no_illumination"):
        D, labels = matrices[m], g.labels
        t_exact = median_ms(lambda: rec.recognition_rates(D, labels), a.repeat)
        exact = rec.recognition_rates(D, labels).rank1_by_gallery_size
        for draws in (20, 200):
            t0 = time.perf_counter()
            sampled = {k: monte_carlo_rank1(D, labels, k, draws, rng) for k in exact}
            t_mc = 1e3 * (time.perf_counter() - t0)
            err = max(abs(sampled[k] - exact[k]) for k in exact)
            rows.append([m, f"{t_exact:.1f}", f"{draws}", f"{t_mc:.1f}", f"{t_mc / t_exact:.1f}x", f"{err:.4f}"])
    table(
        "3. rates for every k (exact closed form against Monte-Carlo galleries)",
        ["method", "exact ms", "draws/probe", "sampled ms", "ratio", "max |error|"],
        rows,
    )
    digest = hashlib.sha256(np.nan_to_num(matrices["full"], posinf=9).tobytes()).hexdigest()[:8]
    print(f"\nset: {g.n_images} images, {len(g.vehicle_ids)} vehicles; full NMD matrix digest {digest}")
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
