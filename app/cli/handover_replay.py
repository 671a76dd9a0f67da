"""``vmatch handover replay DIR [--rate 10] [--server URL]``: a handover folder as a live stream.

The folder (contract layout: cam1/, cam2/, timing.json) becomes a two-camera tunnel on a running
``vmatch serve``: cam1 at 0 m, cam2 at ``camera_distance_m``. Every crop is posted as a detection
(``POST /v1/tunnels/{id}/events`` with ``image_b64``) when its time comes - cam1's at
``t_exit_cam1``, cam2's at ``t_enter_cam2`` with the measured speed - ``--rate`` times faster
than real time (10: a 60 s folder takes 6 s; 0: as fast as the server takes them); then a
heartbeat from both cameras closes the last windows. Watch it at ``/static/tunnel.html?id=...``.
Prints ``{"tunnel", "events", "matches", "correct"?, "viewer"}`` (``correct`` when truth is known).
"""

from __future__ import annotations

import base64
import os
import sys
import time


def add_arguments(h) -> None:
    h.add_argument(
        "--rate", type=float, default=10.0, help="replay: speed-up over real time (default 10; 0 = as fast as possible)"
    )
    h.add_argument("--server", default="http://127.0.0.1:8000", help="replay: the vmatch serve URL")
    h.add_argument("--api-key", default=None, help="replay: X-API-Key (default $VMATCH_API_KEY)")


def replay(root, rate: float, server: str, api_key: str | None = None) -> dict:
    import httpx

    from app.cli import CliError
    from engine.handover.assignment import load_handover_dir

    if not (rate >= 0 and rate < 1e6):
        raise CliError("vmatch handover replay: --rate must be 0 (as fast as possible) or positive")
    hs = load_handover_dir(root)
    headers = {}
    key = api_key or os.environ.get("VMATCH_API_KEY")
    if key:
        headers["X-API-Key"] = key
    events = [(v.time, "cam1", v) for v in hs.candidates] + [(v.time, "cam2", v) for v in hs.templates]
    events.sort(key=lambda e: (e[0], e[1], e[2].id))
    try:
        client = httpx.Client(base_url=server.rstrip("/"), timeout=60, headers=headers)
        r = client.post(
            "/v1/tunnels",
            json={
                "name": f"replay of {hs.root.name}",
                "cameras": [{"id": "cam1", "position_m": 0.0}, {"id": "cam2", "position_m": hs.camera_distance_m}],
            },
        )
    except httpx.HTTPError as exc:
        raise CliError(
            f"vmatch handover replay: cannot reach {server} ({exc.__class__.__name__}); is `vmatch serve` running?"
        ) from None
    if r.status_code != 201:
        raise CliError(f"vmatch handover replay: {server} answered {r.status_code}: {_detail(r)}")
    tid = r.json()["id"]
    bar = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(events), desc="replaying", file=sys.stderr)
    t0_wall, t0 = time.monotonic(), events[0][0] if events else 0.0
    i = 0
    while i < len(events):
        due = events[i][0]
        if rate > 0:
            wait = (due - t0) / rate - (time.monotonic() - t0_wall)
            if wait > 0:
                time.sleep(wait)
        batch = [events[i]]
        i += 1
        now_t = t0 + (time.monotonic() - t0_wall) * rate if rate > 0 else float("inf")
        while i < len(events) and events[i][0] <= now_t and len(batch) < 50:
            batch.append(events[i])
            i += 1
        body = {"events": [_event(cam, v) for _, cam, v in batch]}
        r = client.post(f"/v1/tunnels/{tid}/events", json=body)
        if r.status_code != 202:
            raise CliError(f"vmatch handover replay: {server} answered {r.status_code}: {_detail(r)}")
        if bar is not None:
            bar.update(len(batch))
    end = (events[-1][0] if events else 0.0) + 1e5
    client.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": c, "t": end} for c in ("cam1", "cam2")]})
    if bar is not None:
        bar.close()
    matches = client.get(f"/v1/tunnels/{tid}/matches", params={"limit": 10000}).json()
    out = {
        "tunnel": tid,
        "events": len(events),
        "matches": len(matches),
        "viewer": f"{server.rstrip('/')}/static/tunnel.html?id={tid}",
    }
    if hs.truth:
        out["correct"] = sum(hs.truth.get(m["to"]["id"]) == m["from"]["id"] for m in matches)
    return out


def _event(cam: str, v) -> dict:
    e = {"camera": cam, "id": v.id, "t": v.time, "image_b64": base64.b64encode(v.path.read_bytes()).decode()}
    if cam == "cam2":
        e["speed_kmh"] = v.speed_kmh
    return e


def _detail(r) -> str:
    try:
        return str(r.json().get("detail", r.text))[:300]
    except ValueError:
        return r.text[:300]
