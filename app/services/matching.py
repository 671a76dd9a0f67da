"""Matching two uploads, and recognition of a probe against every enrolled image.

Both answer with one decision: with the ``full`` method, from all the evidence (the NMD,
paint colour, shape and detail cues fused: app.services.evidence, engine.evidence); with the
paper's methods, from the NMD calibration in force for the spectrum (app.services.calibrations,
engine.decision.calibration). A match gets ``p_same`` and ``decision`` (same / different /
unsure) next to its NMD, ``evidence`` (each cue's value and log-likelihood ratio), plus the
per-part residual (engine.decision.residuals) and its heat map preview; recognition gets each
ranked gallery's ``p_same`` and ``open_set``: the best gallery's decision, ``enrolled`` only
when it is "same" (otherwise the probe is answered "not enrolled", and the ranked list still
follows).

Recognition fits the probe once, scores it against all enrolled fits of its spectrum with
``engine.matching.match.nmd_against_many`` (the probe's pose is rendered once per template and reused),
ranks galleries as whole vehicles by their fused evidence (``full``; engine.evidence.gallery)
or by their best (lowest) NMD (the paper's methods), and draws relit previews only for the
top_k: the enrolled image relit in the probe's pose and lighting.

At scale (``VMATCH_RETRIEVAL_MIN_IMAGES`` or more enrolled images of the spectrum, default
2,000) recognition is two-stage: the probe's descriptor (engine.retrieval.descriptor) is searched
in a FAISS index of the enrolled descriptors for ``VMATCH_RETRIEVAL_CANDIDATES`` (300) nearest,
whose compact fits are read from the database and re-ranked by the full NMD
(engine.retrieval.rerank); the answer adds ``retrieval`` and ``timings_ms.search``. The
exhaustive path stays for small galleries, for ``no_illumination`` and as the reference.
"""

from __future__ import annotations

import math
import time

import numpy as np
from sqlalchemy import select

from app.db.models import FitDescriptor, Image
from app.services import progress
from app.services.enrollment import enrolled_ids
from app.services.evidence import pair_answer, ranked_by_evidence, uses_evidence
from app.services.fitting import (
    FitOptions,
    PreparedImage,
    add_views,
    fit_json,
    fit_prepared,
    fit_recipe,
    overlay_preview,
    prepare_upload,
)
from app.services.retrieval import retrieval_for
from app.services.uploads import Upload
from engine.core.errors import NotFoundError
from engine.decision.residuals import part_residuals, preview_residual
from engine.evidence.store import attach_evidence
from engine.matching.fit import Fit
from engine.matching.match import match_fits, nmd_against_many, preview_relit, preview_target_rerendered
from engine.retrieval.compact import COMPACT_METHODS, CompactFit
from engine.retrieval.descriptor import query_vector
from engine.retrieval.rerank import compact_nmd_many


def _nmd_or_none(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def match_uploads(
    services, reference: Upload, target: Upload, ref_opts: FitOptions, tgt_opts: FitOptions, method: str = "full"
) -> dict:
    """Both uploads decoded and checked before either is fitted, then fitted and compared in one
    slot of the fit gate (app.services.fit_gate: arrival order, 503 when the queue is full)."""
    ref_p = prepare_upload(reference, ref_opts, services.settings)
    tgt_p = prepare_upload(target, tgt_opts, services.settings)
    with services.fit_gate.slot():
        return _match_prepared(services, ref_p, tgt_p, ref_opts, method)


def _match_prepared(services, ref_p: PreparedImage, tgt_p: PreparedImage, ref_opts: FitOptions, method: str) -> dict:
    ref_fit, ref_img = fit_prepared(ref_p, services.settings, template_views=True)
    tgt_fit, tgt_img = fit_prepared(tgt_p, services.settings, template_views=True)
    progress.stage("compare")  # app.services.progress: the stages a client can follow
    res = match_fits(ref_fit, tgt_fit, method=method)
    cal = services.calibrations.get(ref_opts.spectrum)
    answer = pair_answer(services.settings, ref_fit, tgt_fit, _nmd_or_none(res.nmd), method, cal)
    parts = part_residuals(res, ref_fit, tgt_fit)
    progress.stage("previews")
    return {
        "nmd": _nmd_or_none(res.nmd),
        **res.template_fields(),
        **answer,
        "calibration": cal.summary(),
        "residuals": {"regions": parts["regions"], "most_different": parts["most_different"]},
        "reference": fit_json(ref_fit),
        "target": fit_json(tgt_fit),
        "method": method,
        "common_pixels": res.common_pixels,
        "previews": {
            "relit": services.previews.save("relit", preview_relit(res, tgt_fit)),
            "target_rerendered": services.previews.save("target_rerendered", preview_target_rerendered(res, tgt_fit)),
            "reference_overlay": overlay_preview(ref_fit, ref_img, services.previews),
            "target_overlay": overlay_preview(tgt_fit, tgt_img, services.previews),
            "residual": services.previews.save("residual", preview_residual(res, tgt_fit, parts)),
        },
    }


def load_fits(services, ids: list[str]) -> dict[str, Fit | CompactFit]:
    """Deserialise stored fits (for the cache's misses), in batches of 500 ids; an image stored
    without its full fit (``VMATCH_STORE_FULL_FITS=false``) gives its compact fit."""
    out: dict[str, Fit | CompactFit] = {}
    with services.sessions() as s:
        for i in range(0, len(ids), 500):
            rows = s.execute(
                select(Image.id, Image.fit_blob, FitDescriptor.compact, Image.evidence)
                .outerjoin(FitDescriptor)
                .where(Image.id.in_(ids[i : i + 500]))
            ).all()
            for image_id, blob, compact, evidence in rows:
                fit = Fit.loads(blob) if blob or compact is None else CompactFit.loads(compact)
                attach_evidence(fit, evidence)  # computed at enrolment (app.services.evidence)
                out[image_id] = fit
    return out


def rank(
    probe: Fit,
    candidates: list[tuple[str, str, str]],
    fits: list[Fit | None],
    method: str = "full",
    settings=None,
) -> list[dict]:
    """Galleries ranked for ``probe``: by the fused gallery evidence when ``settings`` say so
    for ``method`` (app.services.evidence), else by their best NMD (lowest first; not
    comparable = last)."""
    keep = [(c, f) for c, f in zip(candidates, fits) if f is not None]
    if not keep:
        return []
    scores = np.asarray(nmd_against_many(probe, [f for _, f in keep], method=method), dtype=np.float64)
    return _ranked(settings, probe, [c for c, _ in keep], [f for _, f in keep], scores, method)


def _ranked(settings, probe: Fit, candidates: list, fits: list, scores, method: str) -> list[dict]:
    """Galleries ranked from the NMDs ``scores`` of ``fits``: by the fused evidence when
    ``settings`` say so for ``method``, else by the best NMD."""
    if settings is not None and uses_evidence(settings, method):
        return ranked_by_evidence(settings, probe, candidates, fits, np.asarray(scores, np.float64))
    return rank_scores(candidates, scores)


def _decide_ranked(probe: Fit, ranked: list[dict], by_id: dict, method: str, cal) -> None:
    """Each ranked gallery's ``p_same`` and ``decision``: the fused evidence's when the ranking
    carries it, else the NMD calibration's."""
    for m in ranked:
        if "evidence" not in m:
            m.update(cal.answer(m["nmd"], by_id[m["image_id"]].confidence, probe.confidence, method))


def rank_scores(candidates: list[tuple[str, str, str]], scores) -> list[dict]:
    """Galleries ranked by the best of their (image id, gallery id, gallery name)'s scores."""
    best: dict[str, dict] = {}
    for (image_id, gallery_id, gallery_name), score in zip(candidates, scores):
        s = float(score) if math.isfinite(score) else math.inf
        cur = best.get(gallery_id)
        if cur is None or s < cur["_score"]:
            best[gallery_id] = {
                "gallery_id": gallery_id,
                "gallery_name": gallery_name,
                "image_id": image_id,
                "_score": s,
            }
    ranked = sorted(best.values(), key=lambda m: (m["_score"], m["gallery_name"]))
    for m in ranked:
        m["nmd"] = _nmd_or_none(m.pop("_score"))
    return ranked


def open_set(ranked: list[dict], cal) -> dict:
    """Is the probe's vehicle enrolled at all? The best gallery's p_same and decision under the
    calibration in force: ``enrolled`` only when that decision is "same"."""
    best = ranked[0] if ranked else {"decision": "unsure", "p_same": None, "gallery_id": None, "gallery_name": None}
    return {
        "enrolled": best["decision"] == "same",
        "decision": best["decision"],
        "p_same": best["p_same"],
        "gallery_id": best["gallery_id"],
        "gallery_name": best["gallery_name"],
        "calibration": cal.summary(),
    }


def recognize_upload(services, probe_upload: Upload, opts: FitOptions, top_k: int, method: str = "full") -> dict:
    """Exhaustive below ``VMATCH_RETRIEVAL_MIN_IMAGES`` enrolled images of the spectrum (and for
    no_illumination, which needs full fits); two-stage at and above it (``recognize_two_stage``)."""
    t0 = time.perf_counter()
    prepared = prepare_upload(probe_upload, opts, services.settings)  # a bad probe is told so first
    if method in COMPACT_METHODS and retrieval_for(services).at_least(
        opts.spectrum, max(1, services.settings.retrieval_min_images)
    ):
        with services.fit_gate.slot():
            return recognize_two_stage(services, prepared, opts, top_k, method, t0)
    with services.sessions() as s:
        candidates = enrolled_ids(s, opts.spectrum)
    if not candidates:
        raise NotFoundError(f"no gallery holds enrolled {opts.spectrum} images yet; enroll some first")
    with services.fit_gate.slot():
        return _recognize_exhaustive(services, prepared, candidates, opts, top_k, method, t0)


def _recognize_exhaustive(
    services, prepared: PreparedImage, candidates: list, opts: FitOptions, top_k: int, method: str, t0: float
) -> dict:
    probe, image = fit_prepared(prepared, services.settings)
    t_fit = time.perf_counter()
    progress.stage("load")
    fits = services.fit_cache.get_many([c[0] for c in candidates], lambda ids: load_fits(services, ids))
    t_load = time.perf_counter()
    # The probe's template views only help against enrolled fits that have them (not those
    # enrolled before views existed, nor compact fits): about 2 s saved otherwise.
    progress.stage("views")
    if any(getattr(f, "template_views", None) for f in fits):
        add_views(fit_recipe(services.settings), image, probe)
    t2 = time.perf_counter()
    probe_ms, load_ms = 1e3 * ((t_fit - t0) + (t2 - t_load)), 1e3 * (t_load - t_fit)  # views count as fitting
    progress.stage("rank")
    ranked = rank(probe, candidates, fits, method, services.settings)
    t3 = time.perf_counter()
    by_id = {c[0]: f for c, f in zip(candidates, fits)}
    cal = services.calibrations.get(opts.spectrum)
    _decide_ranked(probe, ranked, by_id, method, cal)
    matches = _with_previews(services, probe, ranked, by_id, top_k, method)
    t4 = time.perf_counter()
    return {
        "probe": fit_json(probe),
        "matches": matches,
        "open_set": open_set(ranked, cal),
        "method": method,
        "compared": sum(f is not None for f in fits),
        "timings_ms": {
            "probe_fit": probe_ms,
            "load": load_ms,
            "rank": 1e3 * (t3 - t2),
            "previews": 1e3 * (t4 - t3),
            "total": 1e3 * (t4 - t0),
        },
    }


def _with_previews(services, probe: Fit, ranked: list[dict], by_id: dict, top_k: int, method: str) -> list[dict]:
    progress.stage("previews")
    matches = []
    for m in ranked[:top_k]:
        relit = None
        if m["nmd"] is not None:
            res = match_fits(by_id[m["image_id"]], probe, method=method)
            relit = services.previews.save("relit", preview_relit(res, probe))
        matches.append({**m, "previews": {"relit": relit}})
    return matches


def two_stage_rank(services, probe: Fit, method: str = "full") -> tuple[list[dict], dict, dict]:
    """Galleries ranked for a fitted probe through the index: (ranked, {image id: CompactFit},
    timings ms ``{"search", "load", "rank"}`` plus ``indexed``)."""
    found, ms = retrieval_for(services).candidates(
        probe.spectrum,
        query_vector(probe),
        services.settings.retrieval_candidates,
        with_evidence=uses_evidence(services.settings, method),
    )
    if not found:
        raise NotFoundError(f"no gallery holds enrolled {probe.spectrum} images yet; enroll some first")
    t0 = time.perf_counter()
    fits = [c.fit for c in found]
    scores = compact_nmd_many(probe, fits) if method == "full" else nmd_against_many(probe, fits, method=method)
    cands = [(c.image_id, c.gallery_id, c.gallery_name) for c in found]
    ranked = _ranked(services.settings, probe, cands, fits, scores, method)
    ms["rank"] = 1e3 * (time.perf_counter() - t0)
    ms["candidates"] = len(found)
    return ranked, {c.image_id: c.fit for c in found}, ms


def recognize_two_stage(
    services, prepared: PreparedImage, opts: FitOptions, top_k: int, method: str, t0: float
) -> dict:
    """The probe's descriptor searched in the index (app.services.retrieval) for the
    ``VMATCH_RETRIEVAL_CANDIDATES`` nearest enrolled fits, read from the database on demand and
    re-ranked by the NMD of ``method`` against their compact fits."""
    probe, _ = fit_prepared(prepared, services.settings)  # compact fits hold no template views
    t1 = time.perf_counter()
    progress.stage("rank")
    ranked, by_id, ms = two_stage_rank(services, probe, method)
    t3 = time.perf_counter()
    cal = services.calibrations.get(opts.spectrum)
    _decide_ranked(probe, ranked, by_id, method, cal)
    matches = _with_previews(services, probe, ranked, by_id, top_k, method)
    t4 = time.perf_counter()
    return {
        "probe": fit_json(probe),
        "matches": matches,
        "open_set": open_set(ranked, cal),
        "method": method,
        "compared": ms["candidates"],
        "retrieval": {"two_stage": True, "candidates": ms["candidates"], "indexed": ms["indexed"]},
        "timings_ms": {
            "probe_fit": 1e3 * (t1 - t0),
            "search": ms["search"],
            "load": ms["load"],
            "rank": ms["rank"],
            "previews": 1e3 * (t4 - t3),
            "total": 1e3 * (t4 - t0),
        },
    }
