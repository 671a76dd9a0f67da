"""Hou et al.'s recognition experiment (Section 5) on a folder of galleries.

Protocol (``vmatch evaluate recognition DIR``)
----------------------------------------------
``DIR/<vehicle_id>/<image>.(png|jpg|jpeg)``, one sub-folder per physical vehicle, m = the
fewest images any vehicle has. Every image in turn is the probe; for a gallery size
k = 1 … m−1 each vehicle's gallery holds k of its images (never the probe itself), a
vehicle's score is its best (lowest) NMD over its gallery, and the probe is recognised when
its own vehicle scores strictly lowest (a tie counts as a miss). Rather than sampling
galleries we average over *every* choice of k images per vehicle, chosen independently per
vehicle, in closed form (``expected_rank1``): deterministic, and exact even when the
number of combinations is astronomical. Rank-r rates (CMC) at k = 1 likewise average over
every choice; rivals tied with the true vehicle rank ahead of it.

Worked number: one probe whose own vehicle's other images score NMD [1, 3] and whose only
rival vehicle's images score [2, 4]: with k = 1 the pairs (own, rival) are (1,2) ✓ (1,4) ✓
(3,2) ✗ (3,4) ✓, so its rank-1 rate is 3/4; with k = 2 the minima are 1 < 2, rate 1.

The distance ``D[i, j]`` is the NMD of gallery image j as the *reference* relit into probe
image i as the *target* (the paper relights the gallery model into the probe's pose and
lighting); NaN (a failed fit) counts as +inf, so it never wins.

The folder rules (layout, spectrum) live in engine.evaluation.gallery_folder, the fit cache in
engine.evaluation.fit_cache.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError, VmatchError
from .fit_cache import FitCache, engine_version_tag
from .gallery_folder import (IMAGE_SUFFIXES, GallerySet, KnownView, check_box, load_boxes,
                             load_galleries, load_known_views, read_gallery_image)

__all__ = [  # the experiment, plus the folder and cache helpers it is used with
    "METHODS", "CMC_RANKS", "RecognitionRates", "recognition_rates", "expected_rank1", "expected_cmc",
    "distance_matrix", "distance_matrices", "engine_distances", "comparable_fraction", "nan_as_inf",
    "FitOutcome", "fit_gallery", "pose_agreement", "run_recognition", "FitCache", "engine_version_tag", "IMAGE_SUFFIXES",
    "GallerySet", "KnownView", "load_galleries", "load_known_views", "load_boxes", "read_gallery_image",
]

METHODS = ("full", "uniform_albedo", "average_texture", "no_illumination")
CMC_RANKS = 5


# --------------------------------------------------------------------------- protocol (exact)


def nan_as_inf(values) -> np.ndarray:
    """Float copy with NaN (no comparison) turned into +inf (never wins); +inf stays +inf."""
    a = np.array(values, dtype=np.float64)
    a[np.isnan(a)] = np.inf
    return a


def _min_above_fraction(values: np.ndarray, x: float, k: int) -> float:
    """P(min of a uniformly random k-subset of ``values`` > x) = C(#values > x, k) / C(n, k)."""
    return math.comb(int(np.count_nonzero(values > x)), k) / math.comb(len(values), k)


def expected_rank1(own: np.ndarray, rivals: Sequence[np.ndarray], k: int) -> float:
    """Rank-1 rate of one probe averaged over every gallery choice of size k.

    ``own``: distances of the probe to its own vehicle's other images; ``rivals``: per other
    vehicle, distances to its images. Each gallery is an independent uniform k-subset. The
    own minimum is the r-th smallest own distance with probability C(n−r, k−1)/C(n, k)
    (r = 1 … n), and the probe wins when every rival's minimum is strictly larger.
    """
    own = np.sort(nan_as_inf(own))
    rivals = [nan_as_inf(r) for r in rivals]
    n = len(own)
    if not 1 <= k <= n or any(len(r) < k for r in rivals):
        raise ValueError(f"gallery size {k} needs at least {k} images per vehicle")
    total = 0.0
    for r, a in enumerate(own, start=1):
        p_min = math.comb(n - r, k - 1) / math.comb(n, k)
        if p_min == 0.0 or not np.isfinite(a):
            continue
        p_win = 1.0
        for d in rivals:
            p_win *= _min_above_fraction(d, a, k)
            if p_win == 0.0:
                break
        total += p_min * p_win
    return total


def expected_cmc(own: np.ndarray, rivals: Sequence[np.ndarray], ranks: int = CMC_RANKS) -> np.ndarray:
    """P(true vehicle within the top r), r = 1 … ranks, at gallery size 1, over every choice.

    The own score s is each own distance with equal probability; rival u ranks ahead with
    probability p_u = #(d_u <= s)/n_u (ties ahead), independently, so the number ahead is
    Poisson-binomial (computed by dynamic programming).
    """
    own = nan_as_inf(own)
    rivals = [nan_as_inf(r) for r in rivals]
    out = np.zeros(ranks)
    for s in own:
        ahead = np.zeros(len(rivals) + 1)
        ahead[0] = 1.0
        for d in rivals:
            p = float(np.mean(d <= s))
            ahead[1:] = ahead[1:] * (1 - p) + ahead[:-1] * p
            ahead[0] *= 1 - p
        cum = np.cumsum(ahead)
        out += np.array([cum[min(r, len(cum) - 1)] for r in range(ranks)])
    return out / len(own)


@dataclass
class RecognitionRates:
    """Rates of one method: rank-1 by gallery size, CMC at k = 1, and per-probe detail."""

    rank1_by_gallery_size: dict[int, float]
    cmc_k1: list[float]
    probe_rank1_k1: np.ndarray  # (N,) each probe's rank-1 rate at k = 1
    vehicle_rank1_k1: np.ndarray  # (V,) mean over each vehicle's probes

    def to_json(self) -> dict:
        return {
            "rank1_by_gallery_size": {str(k): float(v) for k, v in self.rank1_by_gallery_size.items()},
            "cmc_k1": [float(x) for x in self.cmc_k1],
        }


def recognition_rates(D: np.ndarray, labels: np.ndarray, gallery_sizes: Sequence[int] | None = None,
                      ranks: int = CMC_RANKS) -> RecognitionRates:
    """Rates of the protocol from a distance matrix ``D[probe, gallery image]`` (diagonal unused).

    ``gallery_sizes`` defaults to 1 … m−1 with m the fewest images of any vehicle.
    """
    D = np.asarray(D, dtype=np.float64)
    labels = np.asarray(labels)
    N = len(labels)
    if D.shape != (N, N):
        raise ValueError(f"distance matrix is {D.shape}, expected ({N}, {N})")
    vehicles = np.unique(labels)
    m = int(min(np.count_nonzero(labels == v) for v in vehicles))
    ks = list(gallery_sizes) if gallery_sizes is not None else list(range(1, m))
    members = {v: np.flatnonzero(labels == v) for v in vehicles}
    per_k = {k: np.zeros(N) for k in ks}
    cmc = np.zeros((N, ranks))
    for i in range(N):
        own_idx = members[labels[i]][members[labels[i]] != i]
        own = D[i, own_idx]
        rivals = [D[i, members[v]] for v in vehicles if v != labels[i]]
        for k in ks:
            per_k[k][i] = expected_rank1(own, rivals, k)
        cmc[i] = expected_cmc(own, rivals, ranks)
    probe_k1 = per_k[1] if 1 in per_k else cmc[:, 0]
    vehicle_k1 = np.array([probe_k1[members[v]].mean() for v in vehicles])
    return RecognitionRates({k: float(per_k[k].mean()) for k in ks}, cmc.mean(axis=0).tolist(),
                            probe_k1, vehicle_k1)


# --------------------------------------------------------------------------- distances


def comparable_fraction(D: np.ndarray) -> float:
    """Share of (probe, gallery image) pairs, i != j, with a finite distance: the rest had a
    failed fit or too few shared known texels (a method's coverage across views)."""
    D = np.asarray(D, dtype=np.float64)
    off = ~np.eye(len(D), dtype=bool)
    return float(np.isfinite(D[off]).mean()) if off.any() else 0.0


# distances_to(target index i, reference indices js) -> NMD of each reference j relit into i.
DistancesTo = Callable[[int, np.ndarray], np.ndarray]


def distance_matrix(n: int, distances_to: DistancesTo, progress: bool = False, desc: str = "") -> np.ndarray:
    """``D[i, j]`` for i != j from a batched similarity function (diagonal = NaN)."""
    return distance_matrices(n, {desc or "nmd": distances_to}, progress)[0][desc or "nmd"]


def distance_matrices(n: int, functions: dict[str, DistancesTo], progress: bool = False,
                      after_row: Callable[[int], None] | None = None) -> tuple[dict[str, np.ndarray], dict[str, float]]:
    """One matrix per named similarity, probe row after probe row (every method of a probe
    before the next probe, so what the engine caches per target serves all methods and can be
    dropped by ``after_row(i)``). Returns the matrices and the seconds spent per name."""
    out = {name: np.full((n, n), np.nan) for name in functions}
    seconds = dict.fromkeys(functions, 0.0)
    desc = "comparing" if len(functions) > 1 else next(iter(functions), "")
    for i in _progress(range(n), progress, desc, total=n):
        js = np.array([j for j in range(n) if j != i], dtype=np.int64)
        for name, fn in functions.items():
            t0 = time.perf_counter()
            if len(js):
                out[name][i, js] = np.asarray(fn(i, js), dtype=np.float64).reshape(len(js))
            seconds[name] += time.perf_counter() - t0
        if after_row is not None:
            after_row(i)
    return out, seconds


def _release_views(fit) -> None:
    """Drop the views of other templates a target fit cached while it was compared (a few MB
    each): its row is done. Only a memory bound; a no-op if the engine keeps no such cache."""
    cache = getattr(fit, "_cache", None)
    if isinstance(cache, dict):
        cache.pop("views", None)


def engine_distances(fits: Sequence, method: str) -> DistancesTo:
    """The engine's NMD between fits as a ``DistancesTo`` (None fits give NaN)."""
    from .. import match as engine_match

    batched = getattr(engine_match, "nmd_against_many", None)

    def distances_to(i: int, js: np.ndarray) -> np.ndarray:
        out = np.full(len(js), np.nan)
        target = fits[i]
        if target is None:
            return out
        ok = [t for t, j in enumerate(js) if fits[j] is not None]
        refs = [fits[js[t]] for t in ok]
        if not refs:
            return out
        if batched is not None:
            vals = batched(target, refs, method)
        else:
            vals = [engine_match.match_fits(r, target, method).nmd for r in refs]
        out[ok] = np.asarray([float(v) for v in vals])
        return out

    return distances_to


def _progress(it, enabled: bool, desc: str, total: int | None = None):
    if not enabled:
        return it
    from tqdm import tqdm

    return tqdm(it, desc=desc, total=total, file=sys.stderr, leave=False)


# --------------------------------------------------------------------------- the experiment


@dataclass
class FitOutcome:
    fits: list  # Fit or None per image
    keys: list[str]
    errors: dict[int, str] = field(default_factory=dict)
    cached: int = 0
    seconds: float = 0.0


def fit_gallery(gallery: GallerySet, cache: FitCache, progress: bool = False,
                fit_fn: Callable | None = None, known: dict[str, KnownView] | None = None,
                boxes: dict[str, tuple] | None = None) -> FitOutcome:
    """Fit every image (cache first). Every file is checked (readable, spectrum rule, its box
    inside it) before any fitting starts, so bad input fails at once with InputError. An
    image the pipeline cannot fit (e.g. NoVehicleFound) is recorded in ``errors`` and counts
    as never matching. ``known`` (``load_known_views``) fits with the true model and pose
    instead of searching; ``boxes`` (``load_boxes``) fits the listed images inside their box."""
    if fit_fn is None:
        from ..fit import fit_image as fit_fn
    t0 = time.perf_counter()
    out = FitOutcome([], [])
    names = gallery.image_names()
    boxes = {} if known is not None else dict(boxes or {})
    for name, path in zip(names, gallery.paths):
        image, data = read_gallery_image(path, gallery.spectrum)
        variant = gallery.spectrum if known is None else f"{gallery.spectrum}|known:{known[name].tag()}"
        if name in boxes:
            check_box(name, boxes[name], image.shape[1], image.shape[0])
            variant += "|box:" + ",".join(f"{v:.2f}" for v in boxes[name])
        out.keys.append(cache.key(data, variant))
    for i, path in enumerate(_progress(gallery.paths, progress, "fitting", total=gallery.n_images)):
        fit = cache.get_fit(out.keys[i])
        failed_before = cache.get_error(out.keys[i]) if fit is None else None
        if fit is not None:
            out.cached += 1
        elif failed_before is not None:
            out.cached += 1
            out.errors[i] = failed_before
        else:
            image, _ = read_gallery_image(path, gallery.spectrum)
            kwargs = {} if known is None else known[names[i]].fit_kwargs(image.shape[1], image.shape[0])
            if names[i] in boxes:
                kwargs["bbox"] = boxes[names[i]]
            try:
                fit = fit_fn(image, gallery.spectrum, **kwargs)
            except VmatchError as exc:  # this image fails, the experiment goes on
                out.errors[i] = str(exc)
                cache.put_error(out.keys[i], str(exc))
                fit = None
            else:
                cache.put_fit(out.keys[i], fit)
        out.fits.append(fit)
    out.seconds = time.perf_counter() - t0
    return out


def pose_agreement(fits: Sequence, names: Sequence[str], known: dict[str, KnownView]) -> dict:
    """How the fits' model and azimuth agree with the ground truth of a manifest:
    ``{"images", "fitted", "model_right", "azimuth_error_median_deg", "azimuth_within_20_deg"}``
    (azimuth error folded into [0, 180]); tells pose-search errors from matching errors."""
    from ..camera import Pose

    right, errors = 0, []
    for fit, name in zip(fits, names):
        if fit is None or name not in known:
            continue
        right += fit.model == known[name].model
        try:
            true_az = Pose.from_dict(known[name].pose).azimuth_deg
        except VmatchError:
            continue
        errors.append(abs((fit.pose.azimuth_deg - true_az + 180.0) % 360.0 - 180.0))
    e = np.asarray(errors)
    return {"images": len(names), "fitted": int(sum(f is not None for f in fits)), "model_right": int(right),
            "azimuth_error_median_deg": round(float(np.median(e)), 2) if len(e) else math.nan,
            "azimuth_within_20_deg": round(float(np.mean(e < 20)), 4) if len(e) else math.nan}


def run_recognition(root: str | Path, methods: Sequence[str] = METHODS, cache_dir: str | Path | None = None,
                    out_dir: str | Path | None = None, progress: bool = False, known_poses: bool = False,
                    use_boxes: bool = True) -> dict:
    """Run the experiment on a galleries folder; write the report when ``out_dir`` is given.

    Returns the contract's JSON (``methods`` → rates) plus n_vehicles, n_images, spectrum,
    poses ("searched" or "known": the manifest's, see ``load_known_views``), boxes ("given":
    every image has one in ``DIR/boxes.json``, "located": none used, or "given for N of M";
    ``use_boxes`` False ignores the file), timings, failed fits and the report path.
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"unknown method {unknown[0] if unknown else '(none)'}; choose among {', '.join(METHODS)}")
    gallery = load_galleries(root)
    known = load_known_views(gallery) if known_poses else None
    boxes = load_boxes(gallery) if use_boxes and not known_poses else {}
    cache = FitCache(cache_dir)
    fits = fit_gallery(gallery, cache, progress, known=known, boxes=boxes)
    n = gallery.n_images
    matrices, method_seconds = {}, {}
    for method in methods:
        D = cache.get_matrix(cache.matrix_key(method, fits.keys))
        if D is not None and D.shape == (n, n):
            matrices[method], method_seconds[method] = D, 0.0
    pending = {m: engine_distances(fits.fits, m) for m in methods if m not in matrices}
    if pending:
        computed, secs = distance_matrices(n, pending, progress, after_row=lambda i: _release_views(fits.fits[i]))
        for m, D in computed.items():
            cache.put_matrix(cache.matrix_key(m, fits.keys), D)
        matrices.update(computed)
        method_seconds.update(secs)
    matrices = {m: matrices[m] for m in methods}
    rates = {m: recognition_rates(matrices[m], gallery.labels) for m in methods}
    result = {
        "methods": {m: {**rates[m].to_json(), "comparable_pairs": comparable_fraction(matrices[m])}
                    for m in methods},
        "n_vehicles": len(gallery.vehicle_ids),
        "n_images": n,
        "images_per_vehicle": gallery.images_per_vehicle,
        "spectrum": gallery.spectrum,
        "poses": "known" if known_poses else "searched",
        "boxes": ("located" if not boxes else "given" if len(boxes) == len(gallery.paths)
                  else f"given for {len(boxes)} of {len(gallery.paths)}"),
        "protocol": "every image is the probe once; rates averaged exactly over every choice of "
                    "k gallery images per vehicle (the probe never in a gallery)",
        "failed_fits": {gallery.image_names()[i]: msg for i, msg in fits.errors.items()},
        "timings_s": {"fits": round(fits.seconds, 3), "fits_cached": fits.cached,
                      "fits_computed": n - fits.cached,
                      **{f"nmd_{m}": round(s, 3) for m, s in method_seconds.items()}},
    }
    if known is None and (gallery.root / "manifest.json").is_file():
        try:  # a ground-truth manifest beside the images: say how well the poses were found
            result["pose_check"] = pose_agreement(fits.fits, gallery.image_names(), load_known_views(gallery))
        except InputError:
            pass
    if out_dir is not None:
        from .report import write_recognition_report

        result["report"] = str(write_recognition_report(out_dir, gallery, result, matrices, rates,
                                                        fits.fits))
    return result
