"""The tunnel service's records: a tunnel and a match as the API answers them, a stored
detection as the matcher's Sighting, and each vehicle's chain of matches (its track)."""

from __future__ import annotations

import math

import numpy as np

from app.db.models import Tunnel, TunnelCamera, TunnelEvent, TunnelMatch
from engine.handover.online import Sighting


def tunnel_json(t: Tunnel, cams: list[TunnelCamera]) -> dict:
    return {
        "id": t.id,
        "name": t.name,
        "cameras": [
            {"id": c.camera, "position_m": c.position_m, "clock": c.clock, "started_t": c.started_t} for c in cams
        ],
        **t.options,
        "created_at": t.created_at.isoformat(),
    }


def match_json(m: TunnelMatch) -> dict:
    return {
        "seq": m.seq,
        "from": {"camera": m.up_camera, "id": m.up_label},
        "to": {"camera": m.down_camera, "id": m.down_label},
        "t": m.t,
        "cost": round(m.cost, 4),
        "confidence": round(m.confidence, 4),
        "score": round(m.score, 5),
        "stage": m.stage,
        "window_end_t": m.window_end,
        "decided_at": m.decided_at,
        "evidence": m.evidence,
    }


def chain_tracks(ms: list[TunnelMatch], n_cameras: int, limit: int) -> list[dict]:
    """Each vehicle's chain of detections cam1 -> cam2 -> ... joined from the final matches, in
    the order its first match was decided; a chain's confidence is the product of its matches'."""
    nxt = {(m.up_camera, m.up_label): m for m in ms}
    downs = {(m.down_camera, m.down_label) for m in ms}
    tracks = []
    for m in sorted(ms, key=lambda m: m.seq):
        start = (m.up_camera, m.up_label)
        if start in downs:
            continue  # not the first sighting of its vehicle
        chain, conf, key = [{"camera": start[0], "id": start[1]}], 1.0, start
        while key in nxt and len(chain) <= n_cameras:
            mm = nxt[key]
            chain.append({"camera": mm.down_camera, "id": mm.down_label, "t": mm.t})
            conf *= mm.confidence
            key = (mm.down_camera, mm.down_label)
        tracks.append({"track": f"{start[0]}/{start[1]}", "sightings": chain, "confidence": round(conf, 4)})
        if len(tracks) >= limit:
            break
    return tracks


def sighting(e: TunnelEvent) -> Sighting:
    sig = np.frombuffer(e.signature, "<f4").reshape(e.sig_shape)
    return Sighting(e.label, e.t, math.nan if e.speed_kmh is None else e.speed_kmh, sig, dict(e.extras))
