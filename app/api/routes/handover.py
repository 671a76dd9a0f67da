"""``POST /v1/handover``: match vehicles entering cam2 (templates) to vehicles that left cam1.

Each vehicle brings either its ``signature`` (as ``POST /v1/signatures`` answers it) or its crop
as ``image_b64`` (base64 PNG/JPEG). ``method`` = ``fused`` (default: learned timing likelihood and
appearance, close calls re-ranked; engine.handover.batch) or ``jelaca`` (the paper's gate and
score, unchanged; engine.handover.assignment). Both answer the same shape; fused assignments also
carry ``cost``, ``confidence``, ``stage`` and ``evidence`` (timing z, signature score, re-rank nats,
the margin to the runner-up), and ``fused.unmatched_evidence`` the declined best pair of each
template left unmatched.
"""

from __future__ import annotations

import base64
import binascii
import math
from typing import Literal

import numpy as np
from fastapi import APIRouter
from pydantic import BaseModel, Field, model_validator

from app.api.numbers import Metres, Seconds, Speed
from app.api.routes.signatures import decode_crop
from engine.core.errors import InputError
from engine.handover.assignment import Gate, Vehicle, match_handover
from engine.handover.batch import fused_handover, vehicles_to_sightings
from engine.handover.fused import Limits
from engine.handover.signatures import DIRECTIONS, compute_signatures, directions_for

router = APIRouter(prefix="/v1", tags=["handover"])
MAX_VEHICLES = 2000
MAX_SIGNATURE_VALUE = 1e3  # signatures are grey means in [0, 1]; far outside is no signature


class SignatureIn(BaseModel):
    """Signatures as ``POST /v1/signatures`` answers them; the diagonals may be left out when
    ``directions`` is 2."""

    vertical: list[float] = Field(..., max_length=4096)
    horizontal: list[float] = Field(..., max_length=4096)
    diagonal: list[float] | None = Field(None, max_length=4096)
    antidiagonal: list[float] | None = Field(None, max_length=4096)


class OneSource(BaseModel):
    """A vehicle given by exactly one of ``signature`` and ``image_b64`` (the subclass declares both)."""

    @model_validator(mode="after")
    def _one_source(self):
        if (self.signature is None) == (self.image_b64 is None):
            raise ValueError("give exactly one of 'signature' and 'image_b64'")
        return self


class _VehicleIn(OneSource):
    id: str = Field(..., min_length=1, max_length=200, description="a label, never used for matching")
    signature: SignatureIn | None = Field(None, description="the vehicle's signatures (all of one length)")
    image_b64: str | None = Field(None, description="the vehicle crop, base64-encoded PNG or JPEG")


class TemplateIn(_VehicleIn):
    t_enter: Seconds = Field(..., description="time it entered cam2, seconds")
    speed_kmh: Speed = Field(..., description="speed measured at cam2, km/h")


class CandidateIn(_VehicleIn):
    t_exit: Seconds = Field(..., description="time it left cam1, seconds")


class HandoverIn(BaseModel):
    method: Literal["fused", "jelaca"] = Field("fused", description="fused (default) or the paper's jelaca")
    camera_distance_m: Metres = Field(500.0, description="metres between the cameras")
    v_min_kmh: Speed = Field(40.0, description="lowest plausible speed")
    v_max_kmh: Speed = Field(130.0, description="highest plausible speed")
    speed_tolerance: float = Field(
        0.3, ge=0, lt=10, allow_inf_nan=False, description="0.3 = +-30 % of the measured speed; 0 = off"
    )
    directions: Literal[2, 4] = Field(4, description="2 = vertical + horizontal, 4 = also both diagonals")
    templates: list[TemplateIn] = Field(..., max_length=MAX_VEHICLES)
    candidates: list[CandidateIn] = Field(..., max_length=MAX_VEHICLES)


class AssignmentOut(BaseModel):
    template: str
    candidate: str
    score: float = Field(..., description="Euclidean norm of the per-direction correlations (max 2 with 4 directions)")
    cost: float | None = Field(None, description="fused: negated log-likelihood ratio of the pair, nats")
    confidence: float | None = Field(None, description="fused: posterior probability of the pair, 0-1")
    stage: int | None = Field(None, description="fused: 1 = timing + signatures decided, 2 = re-ranked close call")
    evidence: dict | None = Field(
        None,
        description="fused: the decision's evidence (engine.handover.evidence): "
        "timing_r, timing_z, timing_nats, signature_score, signature_nats, rerank "
        "(nats per stage-2 measurement), rerank_nats, no_match_nats, margin_nats, "
        "runner_up",
    )


class HandoverOut(BaseModel):
    assignments: list[AssignmentOut]
    unmatched: list[str] = Field(..., description="template ids left without a candidate")
    fused: dict | None = Field(
        None,
        description="fused: how often each stage decided, the learned timing model, "
        "unmatched_evidence (each unmatched template's declined best pair)",
    )


def _finite(v: float, what: str) -> float:
    if not math.isfinite(v):
        raise InputError(f"{what} must be a finite number")
    return v


def decode_b64_crop(text: str, where: str) -> tuple[np.ndarray, bytes]:
    """(grey crop, the encoded bytes) of a base64 PNG/JPEG; InputError naming ``where``."""
    try:
        data = base64.b64decode(text, validate=True)
    except (binascii.Error, ValueError):
        raise InputError(f"{where}: image_b64 is not valid base64") from None
    return decode_crop(data, f"{where} image"), data


def signature_array(s: SignatureIn, ndir: int, where: str, min_length: int | None = None) -> np.ndarray:
    """The first ``ndir`` directions of ``s`` as a (ndir, N) float32 array, all of one length
    (at least ``min_length``) and finite; InputError naming ``where``."""
    rows = [getattr(s, d) for d in DIRECTIONS[:ndir]]
    if any(r is None for r in rows):
        raise InputError(f"{where}: 4-direction matching needs the diagonal and antidiagonal signatures")
    n = len(rows[0])
    if any(len(r) != n for r in rows) or (min_length is not None and n < min_length):
        at_least = "" if min_length is None else f" of at least {min_length}"
        raise InputError(f"{where}: the signatures must all have one length{at_least}")
    return checked_values(np.array(rows, np.float64), where)


def checked_values(sig: np.ndarray, where: str) -> np.ndarray:
    """``sig`` as float32 if every value is finite and within +-MAX_SIGNATURE_VALUE (checked in
    float64, so 1e308 is refused, not cast to inf); InputError naming ``where`` otherwise."""
    if not np.isfinite(sig).all() or np.abs(sig).max(initial=0.0) > MAX_SIGNATURE_VALUE:
        raise InputError(
            f"{where}: signature values must be finite numbers within +-{MAX_SIGNATURE_VALUE:g} "
            f"(grey means lie in [0, 1])"
        )
    return sig.astype(np.float32)


def _signature(v: _VehicleIn, length: int | None, ndir: int, role: str, crops: list | None = None) -> np.ndarray:
    where = f"{role} {v.id!r}"
    if v.image_b64 is not None:
        crop, _ = decode_b64_crop(v.image_b64, where)
        if crops is not None:
            crops.append(crop)
        return compute_signatures(crop, length or 150)
    if crops is not None:
        crops.append(None)
    arr = signature_array(v.signature, ndir, where, min_length=16)
    n = arr.shape[1]
    if length is not None and n != length:
        raise InputError(f"{where}: signature length {n} differs from the others ({length})")
    return arr


@router.post(
    "/handover",
    response_model=HandoverOut,
    response_model_exclude_none=True,
    responses={400: {"description": "bad timing, speeds, signatures or images"}},
)
def handover(body: HandoverIn):
    """Match cam2 vehicles (templates) to cam1 vehicles (candidates) from their signatures or
    crops and their timing, as ``vmatch handover``: the fused method (default) or the paper's
    (``method=jelaca``, the speed gate, signature score and Hungarian assignment)."""
    ndir = len(directions_for(body.directions))
    gate = Gate(
        _finite(body.camera_distance_m, "camera_distance_m"),
        _finite(body.v_min_kmh, "v_min_kmh"),
        _finite(body.v_max_kmh, "v_max_kmh"),
        _finite(body.speed_tolerance, "speed_tolerance"),
    )
    seen: set[str] = set()
    for role, items in (("template", body.templates), ("candidate", body.candidates)):
        seen.clear()
        for v in items:
            if v.id in seen:
                raise InputError(f"{role} id {v.id!r} appears twice")
            seen.add(v.id)
    # Signatures given directly fix the length; images follow it (150 when none is given).
    length = next(
        (len(v.signature.vertical) for v in [*body.templates, *body.candidates] if v.signature is not None), None
    )
    templates, candidates = [], []
    crops_t, crops_c = [], []
    for t in body.templates:
        sig = _signature(t, length, ndir, "template", crops_t)
        length = sig.shape[1]
        templates.append(
            Vehicle(
                t.id,
                _finite(t.t_enter, f"t_enter of {t.id!r}"),
                _finite(t.speed_kmh, f"speed_kmh of {t.id!r}"),
                signature=sig,
            )
        )
    for c in body.candidates:
        sig = _signature(c, length, ndir, "candidate", crops_c)
        length = sig.shape[1]
        candidates.append(Vehicle(c.id, _finite(c.t_exit, f"t_exit of {c.id!r}"), signature=sig))
    if body.method == "jelaca":
        return match_handover(templates, candidates, gate, body.directions, length or 150)
    limits = Limits(gate.camera_distance_m, gate.v_min_kmh, gate.v_max_kmh)
    st = vehicles_to_sightings(templates, [v.signature[:ndir] for v in templates], crops_t)
    sc = vehicles_to_sightings(candidates, [v.signature[:ndir] for v in candidates], crops_c)
    res = fused_handover(st, sc, limits, body.directions)
    res["fused"].pop("order", None)
    return res
