"""Hou et al.'s recognition experiment (Section 5) on a folder of galleries.

Protocol (``vmatch evaluate recognition DIR``)
----------------------------------------------
``DIR/<vehicle_id>/<image>.(png|jpg|jpeg)``, one sub-folder per physical vehicle, m = the
fewest images any vehicle has. Every image in turn is the probe; for a gallery size
k = 1 … m−1 each vehicle's gallery holds k of its images (never the probe itself), a
vehicle's score is its best (lowest) NMD over its gallery, and the probe is recognised when
its own vehicle scores strictly lowest (a tie counts as a miss). Rather than sampling
galleries we average over *every* choice of k images per vehicle, chosen independently per
vehicle, in closed form (``engine.evaluation.rates.expected_rank1``): deterministic, and exact even when the
number of combinations is astronomical. Rank-r rates (CMC) at k = 1 likewise average over
every choice; rivals tied with the true vehicle rank ahead of it.

Beyond the paper, per method: mAP as FastReID defines it for multi-shot galleries and the
ROC of every (probe, other image) pair with AUC, EER and TAR at FAR 1 % / 0.1 %
(``retrieval_metrics``).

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
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.core.errors import InputError, VmatchError
from engine.matching.recipe import DEFAULT_RECIPE, FitRecipe

from .decision_metrics import matrix_pairs, mean_average_precision, verification_rates
from .fit_cache import FitCache, engine_version_tag
from .gallery_folder import (
    IMAGE_SUFFIXES,
    GallerySet,
    KnownView,
    check_box,
    load_boxes,
    load_galleries,
    load_known_views,
    read_gallery_image,
)
from .parallel import compare_in_pool, engine_distances, fit_images, progress_iter, worker_pool
from .rates import (
    CMC_RANKS,
    DistancesTo,
    RecognitionRates,
    comparable_fraction,
    expected_cmc,
    expected_rank1,
    nan_as_inf,
    recognition_rates,
)
from .report import write_recognition_report

__all__ = [  # the experiment, plus the folder and cache helpers it is used with
    "METHODS",
    "CMC_RANKS",
    "RecognitionRates",
    "recognition_rates",
    "expected_rank1",
    "expected_cmc",
    "distance_matrix",
    "distance_matrices",
    "engine_distances",
    "retrieval_metrics",
    "comparable_fraction",
    "nan_as_inf",
    "FitOutcome",
    "fit_gallery",
    "pose_agreement",
    "run_recognition",
    "FitCache",
    "engine_version_tag",
    "IMAGE_SUFFIXES",
    "GallerySet",
    "KnownView",
    "load_galleries",
    "load_known_views",
    "load_boxes",
    "read_gallery_image",
]

METHODS = ("full", "uniform_albedo", "average_texture", "no_illumination")


def distance_matrix(n: int, distances_to: DistancesTo, progress: bool = False, desc: str = "") -> np.ndarray:
    """``D[i, j]`` for i != j from a batched similarity function (diagonal = NaN)."""
    return distance_matrices(n, {desc or "nmd": distances_to}, progress)[0][desc or "nmd"]


def distance_matrices(
    n: int, functions: dict[str, DistancesTo], progress: bool = False, after_row: Callable[[int], None] | None = None
) -> tuple[dict[str, np.ndarray], dict[str, float]]:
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


def retrieval_metrics(D: np.ndarray, labels: np.ndarray) -> dict:
    """mAP (FastReID, every other image as the gallery) and, over every ordered pair of
    distinct images, ROC AUC, EER and TAR at FAR 1 % / 0.1 % (engine.evaluation.decision_metrics)."""
    d, same = matrix_pairs(D, labels)
    return {"map": mean_average_precision(D, labels), **verification_rates(d, same)}


def _mode(progress) -> str | None:
    """``progress`` as a mode of engine.evaluation.parallel: True -> "bar", False -> None."""
    return "bar" if progress is True else (progress or None)


def _progress(it, progress, desc: str, total: int):
    return progress_iter(it, _mode(progress), desc, total)


# --------------------------------------------------------------------------- the experiment


@dataclass
class FitOutcome:
    """What ``fit_gallery`` made: a fit (or None) and cache key per image, the failures, the cache hits, seconds."""

    fits: list  # Fit or None per image
    keys: list[str]
    errors: dict[int, str] = field(default_factory=dict)
    cached: int = 0
    seconds: float = 0.0


def fit_gallery(
    gallery: GallerySet,
    cache: FitCache,
    progress: bool = False,
    fit_fn: Callable | None = None,
    known: dict[str, KnownView] | None = None,
    boxes: dict[str, tuple] | None = None,
    recipe: FitRecipe = DEFAULT_RECIPE,
    workers: int = 1,
    pool=None,
) -> FitOutcome:
    """Fit every image (cache first). Every file is checked (readable, spectrum rule, its box
    inside it) before any fitting starts, so bad input fails at once with InputError. An
    image the pipeline cannot fit (e.g. NoVehicleFound) is recorded in ``errors`` and counts
    as never matching. ``known`` (``load_known_views``) fits with the true model and pose
    instead of searching; ``boxes`` (``load_boxes``) fits the listed images inside their box.
    ``recipe`` (engine.matching.recipe): how a searched fit is made (default the service's:
    template views on, adapted shape off); its ``cache_tag`` joins the cache key. Known-pose
    fits search nothing, so neither option applies to them. ``fit_fn`` replaces ``fit_image``.
    ``workers`` > 1 fits the uncached images in a spawn process pool (engine.evaluation.parallel;
    same fits, in input order; or ``pool``, a ``worker_pool``); ``progress`` True / "bar", "log"
    or False (the same module)."""
    recipe = recipe.searched(known is None)
    t0 = time.perf_counter()
    out = FitOutcome([], [])
    names = gallery.image_names()
    boxes = {} if known is not None else dict(boxes or {})
    sizes = []
    for name, path in zip(names, gallery.paths):
        image, data = read_gallery_image(path, gallery.spectrum)
        sizes.append((image.shape[1], image.shape[0]))
        variant = gallery.spectrum if known is None else f"{gallery.spectrum}|known:{known[name].tag()}"
        if name in boxes:
            check_box(name, boxes[name], image.shape[1], image.shape[0])
            variant += "|box:" + ",".join(f"{v:.2f}" for v in boxes[name])
        out.keys.append(cache.key(data, variant + recipe.cache_tag))
    out.fits = [None] * len(gallery.paths)
    tasks = []  # (index, path, fit kwargs) of the images to fit
    for i, path in enumerate(gallery.paths):
        fit = cache.get_fit(out.keys[i])
        failed_before = cache.get_error(out.keys[i]) if fit is None else None
        if fit is not None:
            out.cached += 1
            out.fits[i] = fit
        elif failed_before is not None:
            out.cached += 1
            out.errors[i] = failed_before
        else:
            kwargs = {} if known is None else known[names[i]].fit_kwargs(*sizes[i])
            if names[i] in boxes:
                kwargs["bbox"] = boxes[names[i]]
            tasks.append((i, path, kwargs))

    def store(i: int, fit, error: str | None) -> None:  # as each fit ends, so an interrupted run keeps it
        if fit is None:
            out.errors[i] = error or "not fitted"
            cache.put_error(out.keys[i], out.errors[i])
        else:
            out.fits[i] = fit
            cache.put_fit(out.keys[i], fit)

    fit_images(tasks, gallery.spectrum, recipe, workers, _mode(progress), fit_fn, on_result=store, pool=pool)
    out.errors = dict(sorted(out.errors.items()))
    out.seconds = time.perf_counter() - t0
    return out


def _matrices(fits: FitOutcome, cache: FitCache, methods: Sequence[str], n: int, progress, pool=None):
    """Every method's NMD matrix (cached ones read, the rest computed and stored: in ``pool``'s
    workers when given, else here), in ``methods`` order, and the seconds spent per method."""
    matrices, method_seconds = {}, {}
    for method in methods:
        D = cache.get_matrix(cache.matrix_key(method, fits.keys))
        if D is not None and D.shape == (n, n):
            matrices[method], method_seconds[method] = D, 0.0
    pending = [m for m in methods if m not in matrices]
    if pending and pool is not None:
        computed, secs = compare_in_pool(pool, fits.fits, pending, _mode(progress))
    elif pending:
        from engine.matching.match import drop_rendered_views  # a row done: its target's renders go

        computed, secs = distance_matrices(
            n,
            {m: engine_distances(fits.fits, m) for m in pending},
            progress,
            after_row=lambda i: drop_rendered_views(fits.fits[i]),
        )
    if pending:
        for m, D in computed.items():
            cache.put_matrix(cache.matrix_key(m, fits.keys), D)
        matrices.update(computed)
        method_seconds.update(secs)
    return {m: matrices[m] for m in methods}, method_seconds


def pose_agreement(fits: Sequence, names: Sequence[str], known: dict[str, KnownView]) -> dict:
    """How the fits' model and azimuth agree with the ground truth of a manifest:
    ``{"images", "fitted", "model_right", "azimuth_error_median_deg", "azimuth_within_20_deg"}``
    (azimuth error folded into [0, 180]); tells pose-search errors from matching errors."""
    from engine.core.camera import Pose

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
    return {
        "images": len(names),
        "fitted": int(sum(f is not None for f in fits)),
        "model_right": int(right),
        "azimuth_error_median_deg": round(float(np.median(e)), 2) if len(e) else math.nan,
        "azimuth_within_20_deg": round(float(np.mean(e < 20)), 4) if len(e) else math.nan,
    }


def evidence_model(evidence, spectrum: str, by_default: bool):
    """The EvidenceModel an experiment uses: ``evidence`` itself, the packaged one of
    ``spectrum`` when None and ``by_default``, or None (False); InputError for the other spectrum."""
    if evidence is False or (evidence is None and not by_default):
        return None
    from engine.evidence.fusion import default_evidence

    model = default_evidence(spectrum) if evidence is None or evidence is True else evidence
    if model.spectrum != spectrum:
        raise InputError(
            f"the evidence model was made for {model.spectrum} images, not {spectrum}; they calibrate apart"
        )
    return model


def run_recognition(
    root: str | Path,
    methods: Sequence[str] = METHODS,
    cache_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    progress: bool = False,
    known_poses: bool = False,
    use_boxes: bool = True,
    recipe: FitRecipe = DEFAULT_RECIPE,
    workers: int = 1,
    evidence=None,
) -> dict:
    """Run the experiment on a galleries folder; write the report when ``out_dir`` is given.

    Returns the contract's JSON (``methods`` → rates) plus n_vehicles, n_images, spectrum,
    poses ("searched" or "known": the manifest's, see ``load_known_views``), boxes ("given":
    every image has one in ``DIR/boxes.json``, "located": none used, or "given for N of M";
    ``use_boxes`` False ignores the file), timings, failed fits and the report path.
    ``recipe`` (engine.matching.recipe.FitRecipe): ``template_views`` False compares every pair
    under the reference's own template (the paper's scheme) instead of averaging over the
    shared car templates; ``adapted_shape`` fits with the adapted shape (engine.templates.shape).
    ``evidence``: the evidence ablation (engine.evaluation.evidence_eval, under ``"evidence"``)
    with this EvidenceModel; None: the packaged model of the folder's spectrum when "full" is
    among ``methods``; False: none.
    """
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"unknown method {unknown[0] if unknown else '(none)'}; choose among {', '.join(METHODS)}")
    gallery = load_galleries(root)
    known = load_known_views(gallery) if known_poses else None
    boxes = load_boxes(gallery) if use_boxes and not known_poses else {}
    cache = FitCache(cache_dir)
    with worker_pool(workers) as pool:  # the workers fit, then compare
        fits = fit_gallery(gallery, cache, progress, known=known, boxes=boxes, recipe=recipe, pool=pool)
        matrices, method_seconds = _matrices(fits, cache, methods, gallery.n_images, progress, pool)
        model = evidence_model(evidence, gallery.spectrum, "full" in methods)
        if model is not None and "full" not in matrices:
            full, secs = _matrices(fits, cache, ["full"], gallery.n_images, progress, pool)
            matrices_full, method_seconds["full"] = full["full"], secs["full"]
        elif model is not None:
            matrices_full = matrices["full"]
    n = gallery.n_images
    rates = {m: recognition_rates(matrices[m], gallery.labels) for m in methods}
    result = {
        "methods": {
            m: {
                **rates[m].to_json(),
                **retrieval_metrics(matrices[m], gallery.labels),
                "comparable_pairs": comparable_fraction(matrices[m]),
            }
            for m in methods
        },
        "n_vehicles": len(gallery.vehicle_ids),
        "n_images": n,
        "images_per_vehicle": gallery.images_per_vehicle,
        "spectrum": gallery.spectrum,
        "poses": "known" if known_poses else "searched",
        "boxes": (
            "located"
            if not boxes
            else "given"
            if len(boxes) == len(gallery.paths)
            else f"given for {len(boxes)} of {len(gallery.paths)}"
        ),
        **recipe.searched(not known_poses).describe(),  # "templates" and "shape"
        "protocol": "every image is the probe once; rates averaged exactly over every choice of "
        "k gallery images per vehicle (the probe never in a gallery)",
        "failed_fits": {gallery.image_names()[i]: msg for i, msg in fits.errors.items()},
        "timings_s": {
            "fits": round(fits.seconds, 3),
            "fits_cached": fits.cached,
            "fits_computed": n - fits.cached,
            **{f"nmd_{m}": round(s, 3) for m, s in method_seconds.items()},
        },
    }
    if known is None and (gallery.root / "manifest.json").is_file():
        try:  # a ground-truth manifest beside the images: say how well the poses were found
            result["pose_check"] = pose_agreement(fits.fits, gallery.image_names(), load_known_views(gallery))
        except InputError:
            pass
    if model is not None:
        from .evidence_eval import evidence_recognition

        t0 = time.perf_counter()
        result["evidence"] = evidence_recognition(model, fits.fits, gallery.labels, matrices_full, gallery.root)
        result["timings_s"]["evidence"] = round(time.perf_counter() - t0, 3)
    if out_dir is not None:
        result["report"] = str(write_recognition_report(out_dir, gallery, result, matrices, rates, fits.fits))
    return result
