"""Verification on a folder of galleries: same / different decisions and their metrics.

Protocol (``vmatch evaluate verification DIR``)
-----------------------------------------------
Pairs: every unordered pair of two images of one vehicle (a *same* pair) and as many pairs of
images of two different vehicles, drawn uniformly without replacement with a fixed seed (all
of them when there are fewer). In a pair (i, j), i < j in the folder's order, image i is the
reference relit into image j, the target (as ``vmatch match i j``). Each image is fitted once
(``engine.evaluation.fit_cache``: the same cache, keys and boxes as ``evaluate recognition``,
whose NMD matrices are reused when present).

Per method: AUC, EER, TAR at FAR 1 % and 0.1 % of the NMD alone (engine.evaluation.
decision_metrics), and, through the calibration in force (the packaged default of the
folder's spectrum unless one is given), ECE of ``p_same``, ``decision_error`` (pairs called
same or different wrongly, over all pairs), the same errors over the decided pairs, and the
share called unsure. A calibration made from this folder's pairs (``made_calibration``) is
returned for ``--save-calibration``.

Worked number: 8 vehicles of 5 images give 8 * C(5, 2) = 80 same pairs and 80 of the
C(40, 2) - 80 = 700 different pairs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.core.errors import InputError
from engine.decision.calibration import (
    DEFAULT_DIFFERENT_AT,
    DEFAULT_SAME_AT,
    Calibration,
    default_calibration,
    fit_method_calibration,
    now_iso,
)
from engine.matching.recipe import DEFAULT_RECIPE, FitRecipe

from .decision_metrics import (
    decision_rates,
    ece_of_a_calibrated_p,
    expected_calibration_error,
    reliability,
    verification_rates,
)
from .fit_cache import FitCache
from .gallery_folder import load_boxes, load_galleries, load_known_views
from .recognition_eval import METHODS, engine_distances, fit_gallery

DEFAULT_SEED = 0


@dataclass
class PairSet:
    """Pairs of a folder: reference and target image indices, and whether they are one vehicle."""

    ref: np.ndarray
    tgt: np.ndarray
    same: np.ndarray

    @property
    def counts(self) -> dict:
        """Same and different pairs."""
        return {"same": int(self.same.sum()), "different": int((~self.same).sum())}


def sample_pairs(labels, seed: int = DEFAULT_SEED) -> PairSet:
    """Every same-vehicle pair and as many different-vehicle pairs (seeded; see module docstring)."""
    labels = np.asarray(labels)
    i, j = np.triu_indices(len(labels), k=1)
    same = labels[i] == labels[j]
    si, sj = i[same], j[same]
    di, dj = i[~same], j[~same]
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(di), size=min(len(si), len(di)), replace=False))
    ref = np.r_[si, di[pick]]
    tgt = np.r_[sj, dj[pick]]
    return PairSet(ref, tgt, np.r_[np.ones(len(si), bool), np.zeros(len(pick), bool)])


def pair_distances(fits: Sequence, pairs: PairSet, method: str, matrix: np.ndarray | None = None) -> np.ndarray:
    """NMD of each pair (reference relit into target); from ``matrix[target, reference]`` when
    given, otherwise computed target by target (one batched call per target)."""
    if matrix is not None:
        return matrix[pairs.tgt, pairs.ref].astype(np.float64)
    from engine.matching.match import drop_rendered_views

    out = np.full(len(pairs.ref), np.nan)
    fn = engine_distances(fits, method)
    for t in np.unique(pairs.tgt):
        sel = np.flatnonzero(pairs.tgt == t)
        out[sel] = fn(int(t), pairs.ref[sel])
        drop_rendered_views(fits[t])  # this target is done: its renders of other templates go
    return out


def _confidences(fits: Sequence, idx: np.ndarray) -> np.ndarray:
    """Each indexed fit's confidence (None: no confidence known, 1; a failed fit, 0)."""
    out = []
    for k in idx:
        f = fits[int(k)]
        out.append(0.0 if f is None else 1.0 if getattr(f, "confidence", None) is None else float(f.confidence))
    return np.asarray(out)


def method_metrics(
    nmd: np.ndarray,
    c_ref: np.ndarray,
    c_tgt: np.ndarray,
    same: np.ndarray,
    calibration: Calibration | None,
    method: str,
) -> tuple[dict, np.ndarray | None]:
    """The contract's per-method numbers, plus the pairs' p_same (None without a model)."""
    out = verification_rates(nmd, same)
    out["comparable_pairs"] = float(np.isfinite(nmd).mean())
    model = None if calibration is None else calibration.methods.get(method)
    if model is None:
        out.update(
            {
                k: None
                for k in ("ece", "ece_calibrated_floor", "decision_error", "decision_error_decided", "unsure_fraction")
            }
        )
        return out, None
    p = model.p_same(nmd, c_ref, c_tgt)
    out["ece"] = expected_calibration_error(p, same)
    out["ece_calibrated_floor"] = ece_of_a_calibrated_p(p)
    out.update(decision_rates(calibration.decide(p), same))
    out["reliability"] = reliability(p, same).to_json()
    return out, p


def run_verification(
    root: str | Path,
    methods: Sequence[str] = METHODS,
    cache_dir: str | Path | None = None,
    out_dir: str | Path | None = None,
    progress: bool = False,
    use_boxes: bool = True,
    calibration: Calibration | None = None,
    seed: int = DEFAULT_SEED,
    known_poses: bool = False,
    thresholds: tuple[float, float] = (DEFAULT_DIFFERENT_AT, DEFAULT_SAME_AT),
    recipe: FitRecipe = DEFAULT_RECIPE,
    workers: int = 1,
    evidence=None,
    make_evidence: bool = False,
) -> dict:
    """Run the protocol on a galleries folder; returns the contract's JSON plus detail, and
    under ``"made_calibration"`` the Calibration made from this folder (a Python object, for
    the caller to save; not JSON). ``evidence``: the evidence ablation under ``"evidence"``
    (engine.evaluation.evidence_eval; an EvidenceModel, None the packaged one when "full" is
    among ``methods``, False none). ``make_evidence``: also fit an evidence model on every image
    pair of this folder (the full method's NMD matrix, cached or computed), returned under
    ``"made_evidence"`` (an EvidenceModel, for the caller to save). ``known_poses``: fit with
    the manifest's model and pose (``load_known_views``; no pose search), which tells pose errors from matching errors.
    ``recipe`` as ``run_recognition`` (engine.matching.recipe.FitRecipe: template views,
    adapted shape); ``workers`` the fitting processes (engine.evaluation.parallel)."""
    unknown = [m for m in methods if m not in METHODS]
    if unknown or not methods:
        raise InputError(f"unknown method {unknown[0] if unknown else '(none)'}; choose among {', '.join(METHODS)}")
    gallery = load_galleries(root)
    if calibration is None:
        calibration, in_force = default_calibration(gallery.spectrum), "default"
    else:
        in_force = "given"
    if calibration.spectrum != gallery.spectrum:
        raise InputError(
            f"the calibration was made for {calibration.spectrum} images but {gallery.root} is "
            f"{gallery.spectrum}; visible and nir calibrate apart"
        )
    known = load_known_views(gallery) if known_poses else None
    boxes = load_boxes(gallery) if use_boxes and not known_poses else {}
    cache = FitCache(cache_dir)
    fits = fit_gallery(gallery, cache, progress, known=known, boxes=boxes, recipe=recipe, workers=workers)
    pairs = sample_pairs(gallery.labels, seed)
    c_ref, c_tgt = _confidences(fits.fits, pairs.ref), _confidences(fits.fits, pairs.tgt)
    t0 = time.perf_counter()
    per_method, nmds, probs, made = {}, {}, {}, {}
    for m in methods:
        D = cache.get_matrix(cache.matrix_key(m, fits.keys))
        if D is not None and D.shape != (gallery.n_images,) * 2:
            D = None
        nmds[m] = pair_distances(fits.fits, pairs, m, D)
        per_method[m], probs[m] = method_metrics(nmds[m], c_ref, c_tgt, pairs.same, calibration, m)
        try:
            made[m] = fit_method_calibration(nmds[m], c_ref, c_tgt, pairs.same)
        except InputError:
            pass
    seconds = time.perf_counter() - t0
    names = gallery.image_names()
    boxes_text = (
        "known poses"
        if known_poses
        else "located"
        if not boxes
        else "given"
        if len(boxes) == len(gallery.paths)
        else f"given for {len(boxes)} of {len(gallery.paths)}"
    )
    said = recipe.searched(not known_poses).describe()
    templates_text, shape_text = said["templates"], said["shape"]
    said = {"boxes": boxes_text, "templates": templates_text, "shape": shape_text}
    asked = (evidence, methods, make_evidence)
    evidence_part, made_ev = _evidence(gallery, fits, cache, pairs, nmds, asked, said, thresholds)
    made_cal = None
    if made:
        made_cal = Calibration(
            gallery.spectrum,
            made,
            thresholds[1],
            thresholds[0],
            now_iso(),
            {
                "data": str(gallery.root),
                "n_vehicles": len(gallery.vehicle_ids),
                "n_images": gallery.n_images,
                "pairs": pairs.counts,
                "seed": seed,
                "boxes": boxes_text,
                "engine_version": cache.version,
                "templates": templates_text,
                "shape": shape_text,
                "protocol": "vmatch evaluate verification: every same-vehicle pair, as many sampled "
                "different-vehicle pairs; lower-index image as the reference",
            },
        )
    result = {
        "pairs": pairs.counts,
        "methods": per_method,
        "n_vehicles": len(gallery.vehicle_ids),
        "n_images": gallery.n_images,
        "spectrum": gallery.spectrum,
        "boxes": boxes_text,
        "seed": seed,
        "poses": "known" if known_poses else "searched",
        "templates": templates_text,
        "shape": shape_text,
        "calibration": {"in_force": in_force, **calibration.summary()},
        "fit_confidence": {
            "median": float(np.median([_confidences(fits.fits, [i])[0] for i in range(len(names))])),
            "below_0.5": int(sum(_confidences(fits.fits, [i])[0] < 0.5 for i in range(len(names)))),
        },
        "failed_fits": {names[i]: msg for i, msg in fits.errors.items()},
        "timings_s": {
            "fits": round(fits.seconds, 3),
            "fits_cached": fits.cached,
            "fits_computed": gallery.n_images - fits.cached,
            "pairs": round(seconds, 3),
        },
    }
    if evidence_part is not None:
        result["evidence"] = evidence_part
    if out_dir is not None:
        from .verification_report import write_verification_report

        result["report"] = str(
            write_verification_report(out_dir, gallery, result, pairs, nmds, probs, c_ref, c_tgt, calibration)
        )
    result["made_calibration"] = made_cal
    result["made_evidence"] = made_ev
    return result


def _evidence(gallery, fits, cache, pairs, nmds, asked: tuple, said: dict, thresholds: tuple):
    """The evidence ablation on the pairs and, with ``make``, a model fitted on every pair
    (run_verification; ``asked`` = (evidence, methods, make), ``said`` the fits' boxes,
    templates and shape for the record's source)."""
    from .evidence_eval import evidence_verification, fit_set_model
    from .recognition_eval import _matrices, evidence_model

    evidence, methods, make = asked
    model = evidence_model(evidence, gallery.spectrum, "full" in methods)
    N = gallery.n_images
    full = cache.get_matrix(cache.matrix_key("full", fits.keys)) if (model is not None or make) else None
    full = full if full is not None and full.shape == (N, N) else None
    made = None
    if make:
        if full is None:
            full = _matrices(fits, cache, ["full"], N, False)[0]["full"]
        source = {
            "data": str(gallery.root),
            "n_vehicles": len(gallery.vehicle_ids),
            "n_images": N,
            "engine_version": cache.version,
            **said,
            "protocol": "vmatch evaluate verification --save-evidence: every image pair of the folder "
            "(lower-index image the reference), same and different pairs weighted equally",
        }
        try:
            made = fit_set_model(fits.fits, gallery.labels, full, gallery.spectrum, source, thresholds)
        except InputError:  # too few comparable pairs of either kind: no model (the CLI says so)
            made = None
    if model is None:
        return None, made
    if full is None:
        full = np.full((N, N), np.nan)
        full[pairs.tgt, pairs.ref] = nmds["full"] if "full" in nmds else pair_distances(fits.fits, pairs, "full")
    part = evidence_verification(model, fits.fits, gallery.labels, gallery.vehicle_ids, full, pairs, gallery.root)
    return part, made


def open_set_rates(
    D: np.ndarray, labels, confidences, calibration: Calibration, method: str, enrolled: Sequence[int]
) -> dict:
    """Open-set recognition on a distance matrix ``D[probe, gallery image]``: the vehicles in
    ``enrolled`` have every image enrolled; every image is a probe once (never in its own
    gallery). As ``/v1/recognize`` does, a probe's best gallery is the enrolled vehicle of the
    lowest NMD, its ``p_same`` that of the pair (best image, probe), and the probe is answered
    "not enrolled" unless that decision is "same". Returns, for probes of vehicles not enrolled,
    the share answered "not enrolled" (and called "different", not merely unsure), and for
    enrolled probes the share wrongly answered "not enrolled" and the share given the wrong
    gallery as "same"."""
    D = np.asarray(D, dtype=np.float64)
    labels = np.asarray(labels)
    conf = np.asarray(confidences, dtype=np.float64)
    model = calibration.method(method)
    members = np.flatnonzero(np.isin(labels, list(enrolled)))
    rows = {"enrolled": [], "not_enrolled": []}
    for i in range(len(labels)):
        g = members[members != i]
        d = np.where(np.isfinite(D[i, g]), D[i, g], np.inf)
        k = int(np.argmin(d))
        p = float(model.p_same([None if not np.isfinite(d[k]) else d[k]], [conf[g[k]]], [conf[i]])[0])
        dec = str(calibration.decide(p)[0])
        right = labels[g[k]] == labels[i]
        rows["enrolled" if labels[i] in enrolled else "not_enrolled"].append((dec, right))
    ne, en = rows["not_enrolled"], rows["enrolled"]

    def share(rs, f):
        return float(np.mean([f(d, r) for d, r in rs])) if rs else float("nan")

    return {
        "probes": {"enrolled": len(en), "not_enrolled": len(ne)},
        "not_enrolled_answered_not_enrolled": share(ne, lambda d, r: d != "same"),
        "not_enrolled_called_different": share(ne, lambda d, r: d == "different"),
        "enrolled_answered_not_enrolled": share(en, lambda d, r: d != "same"),
        "enrolled_wrong_gallery_same": share(en, lambda d, r: d == "same" and not r),
    }
