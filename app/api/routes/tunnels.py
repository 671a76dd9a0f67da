"""Streaming tunnel handover: ``POST /v1/tunnels``, ``GET /v1/tunnels/{id}``,
``POST /v1/tunnels/{id}/events``, ``GET /v1/tunnels/{id}/matches?since=SEQ``,
``GET /v1/tunnels/{id}/stream`` (server-sent events), ``GET /v1/tunnels/{id}/tracks``,
``GET /v1/tunnels/{id}/events?since=SEQ`` and a detection's crop.

A detection brings its signatures in any of three forms: ``signature`` as ``POST /v1/signatures``
answers it (``{"vertical": [...], ...}``), as a list of D lists of N numbers, or as base64 of
D x N little-endian float32 (4 x 150 -> 2,400 bytes, 3,200 base64 characters); or the crop as
``image_b64``. Matching: app.services.tunnels and engine.handover.online.
"""

from __future__ import annotations

import asyncio
import base64
import binascii
import json
import math
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Depends, Header, Query, Request
from fastapi.responses import Response, StreamingResponse
from pydantic import BaseModel, Field, model_validator

from app.api.deps import ApiKeyDep, ServicesDep
from app.api.numbers import MAX_CURSOR, Cursor, Pixels, Position, Seconds, Speed
from app.api.routes.handover import OneSource, SignatureIn, checked_values, decode_b64_crop, signature_array
from app.services.tunnels import Detection, TunnelService
from engine.core.errors import InputError
from engine.handover.batch import crop_extras
from engine.handover.signatures import compute_signatures

router = APIRouter(prefix="/v1/tunnels", tags=["tunnels"])
MAX_EVENTS = 5000
MAX_CROP_STORED = 500_000
STREAM_POLL_S = 0.02
STREAM_KEEPALIVE_S = 15.0


def get_tunnels(services: ServicesDep) -> TunnelService:
    svc = services.extras.get("tunnels")
    if svc is None:
        svc = services.extras.setdefault("tunnels", TunnelService(services.sessions))
    return svc


TunnelsDep = Annotated[TunnelService, Depends(get_tunnels)]


class CameraIn(BaseModel):
    id: str = Field(..., min_length=1, max_length=100, description="the camera's label, e.g. 'cam1'")
    position_m: Position = Field(..., description="place along the road, metres (traffic flows to larger values)")


class TunnelIn(BaseModel):
    name: str = Field(..., min_length=1, max_length=200)
    cameras: list[CameraIn] = Field(..., min_length=2, max_length=200)
    v_min_kmh: Speed = Field(40.0, description="lowest plausible speed (absolute gate)")
    v_max_kmh: Speed = Field(130.0, description="highest plausible speed (absolute gate)")
    directions: int = Field(4, description="signatures used: 2 or 4")
    step_s: float = Field(1.0, ge=0.05, le=60, description="step of the sliding windows, seconds")

    @model_validator(mode="after")
    def _check(self):
        if self.directions not in (2, 4):
            raise ValueError("directions must be 2 or 4")
        for c in self.cameras:
            if not math.isfinite(c.position_m):
                raise ValueError(f"position_m of camera {c.id!r} must be a finite number")
        return self


class CameraOut(BaseModel):
    id: str
    position_m: float
    clock: float | None = Field(None, description="latest time the camera reported (events, heartbeats)")
    started_t: float | None = Field(
        None,
        description="when the camera began reporting: the earliest time of its "
        "first post (send a heartbeat when a camera starts, before its traffic)",
    )


class TunnelOut(BaseModel):
    id: str
    name: str
    cameras: list[CameraOut]
    v_min_kmh: float
    v_max_kmh: float
    directions: int
    step_s: float
    created_at: str
    events: int | None = None
    matches: int | None = None
    pairs: list[dict] | None = Field(None, description="per camera pair: the learned timing spread and more")


class EventIn(OneSource):
    camera: str = Field(..., min_length=1, max_length=100)
    id: str = Field(..., min_length=1, max_length=200, description="the camera's own label of the vehicle")
    t: Seconds = Field(..., description="time the vehicle left (or entered) the camera's view, seconds")
    speed_kmh: Speed | None = Field(None, description="speed measured by this camera")
    signature: SignatureIn | list[list[float]] | str | None = Field(
        None, description="signatures: as POST /v1/signatures answers, D lists of N numbers, or base64 float32 D x N"
    )
    image_b64: str | None = Field(None, description="the grey crop, base64 PNG or JPEG (instead of signatures)")
    size_px: list[Pixels] | None = Field(
        None, min_length=2, max_length=2, description="the crop's [width, height] when only signatures are sent"
    )
    grey_quantiles: list[Annotated[float, Field(ge=-100, le=100, allow_inf_nan=False)]] | None = Field(
        None, min_length=10, max_length=10, description="optional: log(q + 0.01) of the crop's grey levels"
    )


class HeartbeatIn(BaseModel):
    camera: str = Field(..., min_length=1, max_length=100)
    t: Seconds = Field(..., description="the camera has sent every detection before this time")


class EventsIn(BaseModel):
    events: list[EventIn] = Field(default_factory=list, max_length=MAX_EVENTS)
    heartbeats: list[HeartbeatIn] = Field(default_factory=list, max_length=1000)


class EventsOut(BaseModel):
    accepted: int = Field(..., description="new detections stored")
    duplicates: int = Field(0, description="detections this camera had already posted (skipped)")
    late: int = Field(0, description="detections older than their pair's closed windows (stored, never matched)")
    decided: int = Field(0, description="matches made final by this call")


class Endpoint(BaseModel):
    camera: str
    id: str | None


class MatchOut(BaseModel):
    seq: int
    from_: Endpoint = Field(..., alias="from")
    to: Endpoint
    t: float = Field(..., description="time the vehicle entered the downstream camera")
    cost: float = Field(..., description="negated log-likelihood ratio of the pair, nats (lower = surer)")
    confidence: float = Field(..., description="posterior probability of the pair, 0-1")
    score: float = Field(..., description="the paper's signature score of the pair")
    stage: int = Field(..., description="1 = timing + signatures decided, 2 = re-ranked close call")
    window_end_t: float = Field(..., description="downstream clock the decision waited for")
    decided_at: float = Field(..., description="server wall clock when it became final (Unix seconds)")
    evidence: dict | None = Field(
        None,
        description=(
            'the decision\'s evidence (engine.handover.evidence), e.g. {"pair": "a17", "timing_r": 0.039, '
            '"timing_z": 0.98, "timing_nats": 1.93, "signature_score": 1.91, "signature_nats": 1.6, '
            '"rerank": {"grey_map": 1.2, "level": 0.9}, "rerank_nats": 2.1, "no_match_nats": -0.05, '
            '"margin_nats": 4.1, "runner_up": "a18"}; for a \'no match\' the best pair it declined '
            "(runner_up null = 'no match'); null for matches stored before it was kept"
        ),
    )

    model_config = {"populate_by_name": True}


class TrackOut(BaseModel):
    track: str
    sightings: list[dict]
    confidence: float


def _signature(e: EventIn, n_dir: int) -> tuple[np.ndarray, dict, bytes | None]:
    where = f"event {e.id!r} of camera {e.camera!r}"
    if e.image_b64 is not None:
        crop, data = decode_b64_crop(e.image_b64, where)
        sig = compute_signatures(crop)[:n_dir]
        return sig, crop_extras(crop, sig), data if len(data) <= MAX_CROP_STORED else None
    s = e.signature
    if isinstance(s, str):
        try:
            raw = base64.b64decode(s, validate=True)
        except (binascii.Error, ValueError):
            raise InputError(f"{where}: signature is not valid base64") from None
        if len(raw) % (4 * n_dir) or not 16 <= len(raw) // (4 * n_dir) <= 4096:
            raise InputError(f"{where}: base64 signature must hold {n_dir} x N float32 values (16 <= N <= 4096)")
        sig = np.frombuffer(raw, "<f4").reshape(n_dir, -1)
    elif isinstance(s, list):
        if len(s) < n_dir or len({len(r) for r in s[:n_dir]}) != 1:
            raise InputError(f"{where}: signature needs {n_dir} lists of one length")
        sig = np.array(s[:n_dir], np.float64)
    else:
        sig = signature_array(s, n_dir, where)
    if not 16 <= sig.shape[1] <= 4096:
        raise InputError(f"{where}: signature length must lie between 16 and 4096")
    sig = checked_values(sig, where)  # float32, as stored: a rebuilt matcher sees the same numbers
    size = None
    if e.size_px is not None:
        if min(e.size_px) < 1:
            raise InputError(f"{where}: size_px must be positive")
        size = e.size_px
    extras = crop_extras(None, sig, size)
    if e.grey_quantiles is not None:
        if not all(math.isfinite(q) for q in e.grey_quantiles):
            raise InputError(f"{where}: grey_quantiles must be finite numbers")
        extras["quantiles"] = list(e.grey_quantiles)
    return sig, extras, None


def _clean(extras: dict) -> dict:
    return {k: v for k, v in extras.items() if not (isinstance(v, float) and not math.isfinite(v))}


@router.post(
    "",
    response_model=TunnelOut,
    status_code=201,
    dependencies=[ApiKeyDep],
    responses={400: {"description": "fewer than two cameras, repeated ids or positions"}},
)
def create_tunnel(body: TunnelIn, tunnels: TunnelsDep):
    """Create a tunnel: a chain of cameras along one road (ids, positions in metres), its speed
    limits and decision step; 201."""
    opts = {
        "v_min_kmh": body.v_min_kmh,
        "v_max_kmh": body.v_max_kmh,
        "directions": body.directions,
        "step_s": body.step_s,
    }
    return tunnels.create(body.name, [(c.id, c.position_m) for c in body.cameras], opts)


@router.get("", response_model=list[TunnelOut])
def list_tunnels(tunnels: TunnelsDep, limit: Annotated[int, Query(ge=1, le=1000)] = 100):
    """The tunnels, newest first."""
    return tunnels.list(limit)


@router.get("/{tunnel_id}", response_model=TunnelOut, responses={404: {"description": "no such tunnel"}})
def get_tunnel(tunnel_id: str, tunnels: TunnelsDep):
    """One tunnel: its cameras and settings, with counts of events, matches and camera pairs."""
    return tunnels.get(tunnel_id)


@router.post(
    "/{tunnel_id}/events",
    response_model=EventsOut,
    status_code=202,
    dependencies=[ApiKeyDep],
    responses={
        400: {"description": "unknown camera, bad time, speed, signature or image"},
        404: {"description": "no such tunnel"},
    },
)
def post_events(tunnel_id: str, body: EventsIn, tunnels: TunnelsDep):
    """Post detections (and camera heartbeats) in time order; 202 once they are committed. The
    windows they close are decided: final matches go to ``/matches`` and to the stream. A resent
    batch is counted as duplicates, never as new detections."""
    n_dir = int(tunnels.options(tunnel_id)["directions"])
    dets = []
    for e in body.events:
        if not math.isfinite(e.t):
            raise InputError(f"event {e.id!r}: t must be a finite number")
        if e.speed_kmh is not None and not math.isfinite(e.speed_kmh):
            raise InputError(f"event {e.id!r}: speed_kmh must be a finite number")
        sig, extras, crop = _signature(e, n_dir)
        dets.append(Detection(e.camera, e.id, float(e.t), e.speed_kmh, sig, _clean(extras), crop))
    lengths = {d.signature.shape[1] for d in dets}
    if len(lengths) > 1:
        raise InputError(f"all signatures of a tunnel must have one length, got {sorted(lengths)}")
    for h in body.heartbeats:
        if not math.isfinite(h.t):
            raise InputError(f"heartbeat of camera {h.camera!r}: t must be a finite number")
    return tunnels.post_events(tunnel_id, dets, [(h.camera, float(h.t)) for h in body.heartbeats])


@router.get(
    "/{tunnel_id}/matches",
    response_model=list[MatchOut],
    response_model_by_alias=True,
    responses={404: {"description": "no such tunnel"}},
)
def list_matches(
    tunnel_id: str,
    tunnels: TunnelsDep,
    since: Cursor = 0,
    limit: Annotated[int, Query(ge=1, le=10000)] = 1000,
    unmatched: Annotated[bool, Query(description="also the detections decided 'no match'")] = False,
):
    """The tunnel's final matches after ``since`` (a match's ``seq``), oldest first;
    ``unmatched=true`` also lists the detections decided 'no match'."""
    return tunnels.matches(tunnel_id, since, limit, unmatched)


@router.get("/{tunnel_id}/tracks", response_model=list[TrackOut], responses={404: {"description": "no such tunnel"}})
def list_tracks(tunnel_id: str, tunnels: TunnelsDep, limit: Annotated[int, Query(ge=1, le=100000)] = 1000):
    """Each vehicle's chain of sightings along the cameras, built from the final matches."""
    return tunnels.tracks(tunnel_id, limit)


@router.get("/{tunnel_id}/events", responses={404: {"description": "no such tunnel"}})
def list_events(
    tunnel_id: str, tunnels: TunnelsDep, since: Cursor = 0, limit: Annotated[int, Query(ge=1, le=10000)] = 1000
) -> list[dict]:
    """Detections in the order they were stored: ``[{"seq", "camera", "id", "t", "speed_kmh", "has_crop"}]``."""
    return tunnels.events(tunnel_id, since, limit)


@router.get(
    "/{tunnel_id}/cameras/{camera}/crops/{label}",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}}, 404: {"description": "no crop stored"}},
)
def get_crop(tunnel_id: str, camera: str, label: str, tunnels: TunnelsDep):
    """The crop of one detection (PNG), where it was posted with ``image_b64``."""
    data = tunnels.crop(tunnel_id, camera, label)
    media = "image/jpeg" if data[:2] == b"\xff\xd8" else "image/png"
    return Response(data, media_type=media, headers={"Cache-Control": "max-age=3600"})


@router.get(
    "/{tunnel_id}/stream",
    responses={200: {"content": {"text/event-stream": {}}}, 404: {"description": "no such tunnel"}},
)
async def stream(
    tunnel_id: str,
    request: Request,
    tunnels: TunnelsDep,
    since: Cursor = 0,
    last_event_id: Annotated[str | None, Header()] = None,
):
    """The final matches as server-sent events (``event: match``, ``id:`` = seq, ``data:`` = the
    record of ``/matches``), from ``since`` (or the ``Last-Event-ID`` a reconnecting client sends)."""
    from starlette.concurrency import run_in_threadpool

    await run_in_threadpool(tunnels.options, tunnel_id)  # 404 before the stream starts
    if last_event_id and last_event_id.isdigit() and len(last_event_id) <= 19:
        since = max(since, min(int(last_event_id), MAX_CURSOR))

    async def gen():
        last, seen, idle = since, -1, 0.0
        yield ": vmatch tunnel stream\n\n"
        while not await request.is_disconnected():
            v = tunnels.versions.get(tunnel_id, 0)
            if v != seen:
                seen = v
                rows = await run_in_threadpool(tunnels.matches, tunnel_id, last, 1000)
                for m in rows:
                    last = m["seq"]
                    yield f"id: {m['seq']}\nevent: match\ndata: {json.dumps(m)}\n\n"
                if len(rows) == 1000:
                    seen = -1  # more to send
                    continue
                idle = 0.0
            await asyncio.sleep(STREAM_POLL_S)
            idle += STREAM_POLL_S
            if idle >= STREAM_KEEPALIVE_S:
                idle = 0.0
                yield ": keep-alive\n\n"

    return StreamingResponse(
        gen(), media_type="text/event-stream", headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    )
