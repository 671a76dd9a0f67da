"""Answers from all the evidence: the evidence model in force, and a match's or a ranking's decision.

With the ``full`` method (the default) and ``VMATCH_EVIDENCE`` on (the default), a match and a
recognition are decided by the fused evidence of engine.evidence: the NMD, the paint colour
(ΔE2000), the shape and the detail cues, each a log-likelihood ratio, summed into ``p_same``
(engine.evidence.fusion), and recognition ranks galleries as whole vehicles by that evidence
(engine.evidence.gallery: its best views). The paper's methods (``uniform_albedo``,
``average_texture``, ``no_illumination``) and ``VMATCH_EVIDENCE=false`` keep the NMD
calibration (engine.decision.calibration) and rank by the lowest NMD, as the contract writes.

The model in force per spectrum: ``VMATCH_EVIDENCE_FILE`` / ``VMATCH_NIR_EVIDENCE_FILE`` when
set (a record ``vmatch evaluate verification --save-evidence`` writes), else the packaged one.

Each enrolled image's evidence is computed once, when it is enrolled, and stored with it
(``images.evidence``, engine.evidence.store); a stored fit read back gets it attached, so a
ranking costs arithmetic only. An image stored before (or by other evidence code) computes it
on first use from its full fit.
"""

from __future__ import annotations

import dataclasses
import functools
import math

from engine.evidence.cues import MISSING, fit_evidence
from engine.evidence.fusion import EvidenceModel, default_evidence, load_evidence
from engine.evidence.gallery import rank_galleries
from engine.evidence.store import evidence_to_bytes


def uses_evidence(settings, method: str) -> bool:
    """True when answers for ``method`` come from the fused evidence (module docstring)."""
    return method == "full" and bool(getattr(settings, "evidence", True))


@functools.lru_cache(maxsize=8)
def _model(spectrum: str, path: str | None) -> EvidenceModel:
    return load_evidence(path, spectrum) if path else default_evidence(spectrum)


def model_for(settings, spectrum: str) -> EvidenceModel:
    """The evidence model in force for ``spectrum`` (module docstring)."""
    path = getattr(settings, "evidence_file" if spectrum == "visible" else "nir_evidence_file", None)
    return _model(spectrum, str(path) if path else None)


def stored_evidence(fit) -> bytes | None:
    """The bytes stored with an enrolled image (None when its evidence cannot be read)."""
    try:
        return evidence_to_bytes(fit_evidence(fit))
    except (TypeError, ValueError):
        return None


def ensure_evidence(fit) -> None:
    """Make sure ``fit`` carries its evidence: stored (attached when read), else computed from a
    full fit; a compact fit stored without evidence has only its pose confidence to say (every
    other cue then adds nothing)."""
    if fit is None or "evidence" in fit._cache:
        return
    if hasattr(fit, "raw_texels"):  # a full Fit: paint, shape and detail can be read from it
        fit_evidence(fit)
        return
    conf = fit.confidence if fit.confidence is not None else 1.0
    fit._cache["evidence"] = dataclasses.replace(MISSING, confidence=float(conf), channels=int(fit.channels))


def _finite(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _cues_out(cues: dict) -> dict:
    return {n: {"value": _finite(c.get("value")), "llr": _finite(c.get("llr"))} for n, c in cues.items()}


def pair_answer(settings, reference, target, nmd: float | None, method: str, calibration) -> dict:
    """``{"p_same", "decision", "evidence"?}`` for one compared pair. With the evidence (module
    docstring) ``evidence`` says each cue's value and what it added to the log-odds, the model
    that decided, and ``nmd_only``: what the NMD calibration alone would have said."""
    nmd_only = calibration.answer(nmd, reference.confidence, target.confidence, method)
    if not uses_evidence(settings, method):
        return nmd_only
    model = model_for(settings, target.spectrum)
    ans = model.answer_fits(reference, target, nmd if nmd is not None else math.nan)
    return {
        "p_same": ans["p_same"],
        "decision": ans["decision"],
        "evidence": {"cues": _cues_out(ans["cues"]), "model": model.summary(), "nmd_only": nmd_only},
    }


def ranked_by_evidence(settings, probe, candidates: list, fits: list, nmd) -> list[dict]:
    """Galleries ranked by the fused gallery evidence: ``candidates`` (image id, gallery id,
    gallery name) with their ``fits`` (None: not comparable, left out) and ``nmd`` (E,) of each
    enrolled fit relit into the probe. Each entry as app.services.matching.rank_scores gives,
    plus ``p_same``, ``decision`` and ``evidence`` (the gallery's cues)."""
    keep = [i for i, f in enumerate(fits) if f is not None]
    if not keep:
        return []
    names = {c[1]: c[2] for c in candidates}
    for i in keep:
        ensure_evidence(fits[i])
    model = model_for(settings, probe.spectrum)
    enrolled = [(candidates[i][0], candidates[i][1], fits[i]) for i in keep]
    ranked = rank_galleries(probe, enrolled, model, nmd=[float(nmd[i]) for i in keep])
    summary = model.summary()
    out = []
    for r in ranked:
        out.append(
            {
                "gallery_id": r["gallery_id"],
                "gallery_name": names.get(r["gallery_id"], ""),
                "image_id": r["image_id"],
                "nmd": _finite(r["nmd"]),
                "p_same": r["p_same"],
                "decision": r["decision"],
                "evidence": {"cues": _cues_out(r["cues"]), "log_odds": r["log_odds"], "model": summary},
            }
        )
    return out
