"""Streaming handover under load, over HTTP, against a real ``vmatch serve`` process (issue 13).

    .venv/bin/python -m bench.bench_streaming [--cameras 20] [--rate 20] [--minutes 5] [--batch-s 1]

Traffic (engine.sim.tunnel_stream): a chain of ``--cameras`` cameras 500 m apart and ``--rate``
detections per second in total over the chain (20 cameras at 20 per second: 1 vehicle per
second through every camera), ``--minutes`` of simulated time in steady state. The client posts
the detections in time order, ``--batch-s`` seconds of traffic per ``POST /v1/tunnels/{id}/events``
(signatures as base64 float32, 3.2 KB each), back to back - as fast as the server takes them,
never waiting for simulated time - after one opening heartbeat per camera at t = 0 (when the
cameras began reporting) and before one heartbeat per camera that closes the last windows.
A second thread listens to ``GET /v1/tunnels/{id}/stream`` (server-sent events).

Measured, for a clean run and for a run whose server is SIGKILLed halfway and restarted on
the same database (the client re-sends the batch that got no answer and reconnects the stream
with ``Last-Event-ID``):
  * every vehicle assigned: downstream detections whose vehicle was seen upstream, matched;
  * correct: matched to the right vehicle;
  * same as batch: the matches equal those of the engine run offline on the same events
    (engine.handover.online, one PairMatcher per pair, flushed);
  * latency: for each match, from the moment the client started the POST carrying the last
    event the decision needed (the one that moved both cameras' clocks past the match's
    ``window_end_t``) to the moment the stream delivered the match; median and p95 (target
    p95 <= 1 s); the restarted run also without the matches pending across the restart;
  * no match delivered twice, no detection decided twice.
"""

from __future__ import annotations

import base64
import json
import os
import signal
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from bench.common import parser, run
from engine.handover.batch import crop_extras
from engine.handover.fused import Limits
from engine.handover.online import PairMatcher, Sighting
from engine.sim.tunnel_stream import camera_names, simulate_chain
from tests.app.live import free_port, start_serve

SPACING = 500.0


def batch_matches(events, cams) -> set[tuple[str, str]]:
    """The offline run: one PairMatcher per camera pair, fed everything, flushed."""
    out = set()
    by_cam = {c: [e for e in events if e.camera == c] for c in cams}
    for a, b in zip(cams, cams[1:]):
        pm = PairMatcher(Limits(SPACING))
        pm.begin_upstream(0.0)  # every camera's opening heartbeat
        for e in by_cam[a]:
            pm.add_candidate(Sighting(e.id, e.t, e.speed_kmh, e.signature, crop_extras(None, e.signature)))
        for e in by_cam[b]:
            pm.add_template(Sighting(e.id, e.t, e.speed_kmh, e.signature, crop_extras(None, e.signature)))
        out |= {(d.candidate, d.template) for d in pm.flush() if d.candidate is not None}
    return out


class Listener(threading.Thread):
    """Reads the SSE stream; reconnects with Last-Event-ID when the server goes away."""

    def __init__(self, url: str) -> None:
        super().__init__(daemon=True)
        self.url, self.got, self.stop, self.last = url, [], threading.Event(), 0
        self.wall = []  # stream delivery delay after the server made each match final
        self.connected = threading.Event()

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                headers = {"Last-Event-ID": str(self.last)} if self.last else {}
                with httpx.stream("GET", self.url, headers=headers, timeout=httpx.Timeout(5.0, read=None)) as r:
                    self.connected.set()
                    data = None
                    for line in r.iter_lines():
                        if line.startswith("data: "):
                            data = json.loads(line[6:])
                        elif line == "" and data is not None:
                            self.got.append((time.perf_counter(), data))
                            self.wall.append(time.time() - data["decided_at"])
                            self.last = data["seq"]
                            data = None
                        if self.stop.is_set():
                            return
            except (httpx.HTTPError, OSError):
                time.sleep(0.1)


def _payload(batch) -> dict:
    return {
        "events": [
            {
                "camera": e.camera,
                "id": e.id,
                "t": e.t,
                "speed_kmh": e.speed_kmh,
                "signature": base64.b64encode(e.signature.astype("<f4").tobytes()).decode(),
            }
            for e in batch
        ]
    }


def run_once(events, cams, batch_s: float, kill_at: float | None, workdir: Path) -> dict:
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    env = {"VMATCH_PRELOAD_FITS": "false", "VMATCH_MAX_BODY_MB": "50"}
    proc = start_serve(workdir, port, env)
    client = httpx.Client(base_url=url, timeout=60)
    tid = client.post(
        "/v1/tunnels",
        json={"name": "bench", "cameras": [{"id": c, "position_m": k * SPACING} for k, c in enumerate(cams)]},
    ).json()["id"]
    lis = Listener(f"{url}/v1/tunnels/{tid}/stream")
    lis.start()
    lis.connected.wait(10)
    t_end = events[-1].t
    batches, cur, edge = [], [], batch_s
    for e in events:
        while e.t >= edge:
            batches.append(cur)
            cur, edge = [], edge + batch_s
        cur.append(e)
    batches.append(cur)
    posts = []  # (send start, camera clocks after it)
    clocks = {c: -1e18 for c in cams}
    kill_index = None if kill_at is None else int(len(batches) * kill_at)
    restart_s = 0.0
    t_post0 = time.perf_counter()
    # cameras say when they begin (t = 0, before any traffic), so a pair knows that a vehicle
    # whose partner would have left the upstream camera earlier has none to find
    r = client.post(f"/v1/tunnels/{tid}/events", json={"heartbeats": [{"camera": c, "t": 0.0} for c in cams]})
    r.raise_for_status()
    for i, b in enumerate(batches + [None]):
        body = _payload(b) if b is not None else {"heartbeats": [{"camera": c, "t": t_end + 1e5} for c in cams]}
        for e in b or []:
            clocks[e.camera] = max(clocks[e.camera], e.t)
        if b is None:
            clocks = {c: t_end + 1e5 for c in cams}
        if i == kill_index:
            proc.send_signal(signal.SIGKILL)  # mid-stream, between two posts
            proc.wait()
            k0 = time.perf_counter()
            proc = start_serve(workdir, port, env)
            restart_s = time.perf_counter() - k0
        while True:
            t0 = time.perf_counter()
            try:
                r = client.post(f"/v1/tunnels/{tid}/events", json=body)
                r.raise_for_status()
                break
            except httpx.HTTPError:
                time.sleep(0.2)  # the server is gone: send the same batch again
        posts.append((t0, dict(clocks), time.time() - (time.perf_counter() - t0)))
    post_s = time.perf_counter() - t_post0
    expected = batch_matches(events, cams)
    deadline = time.monotonic() + 60
    while len({m["seq"] for _, m in lis.got}) < len(expected) and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    lis.stop.set()
    server = client.get(f"/v1/tunnels/{tid}/matches", params={"limit": 10000}).json()
    tracks = client.get(f"/v1/tunnels/{tid}/tracks", params={"limit": 100000}).json()
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=20)
    limits = Limits(SPACING)
    lat, lat_steady = [], []
    seen = {}
    for t_got, m in lis.got:
        seen.setdefault(m["seq"], (t_got, m))
    for t_got, m in seen.values():
        up, down, w = m["from"]["camera"], m["to"]["camera"], m["window_end_t"]
        # the first post after which both clocks had passed what the decision needed
        j = next(k for k, (_, cl, _w) in enumerate(posts) if cl[down] >= w and cl[up] >= w - limits.t_min)
        if os.environ.get("BENCH_DEBUG"):
            actual = max(k for k, p in enumerate(posts) if p[2] <= m["decided_at"])
            if actual != j:
                print(
                    "match",
                    m["seq"],
                    "expected post",
                    j,
                    "decided in post",
                    actual,
                    "w",
                    w,
                    up,
                    down,
                    {c: posts[actual - 1][1][c] for c in (up, down)},
                    {c: posts[j][1][c] for c in (up, down)},
                )
        d = t_got - posts[j][0]
        lat.append(d)
        if kill_index is None or not (kill_index - 3 <= j <= kill_index + 3):
            lat_steady.append(d)
    got = {(m["from"]["id"], m["to"]["id"]) for m in server}
    vehicle = {e.id: e.vehicle for e in events}
    seen_at = {(e.vehicle, e.camera) for e in events}
    prev = {c: cams[k - 1] for k, c in enumerate(cams) if k}
    need = {e.id for e in events if e.camera in prev and (e.vehicle, prev[e.camera]) in seen_at}
    matched_down = {d for _, d in got}
    downs = [m["to"]["id"] for m in server]
    return {
        "events": len(events),
        "posts": len(batches) + 1,
        "post_s": post_s,
        "events_per_s": len(events) / post_s,
        "restart_s": restart_s,
        "needing_match": len(need),
        "assigned": len(need & matched_down),
        "correct": sum(vehicle[u] == vehicle[d] for u, d in got),
        "matches": len(got),
        "same_as_batch": got == expected,
        "batch_matches": len(expected),
        "diff_vs_batch": len(got ^ expected),
        "stream_delivered": len(seen),
        "stream_duplicates": len(lis.got) - len(seen),
        "decided_twice": len(downs) - len(set(downs)),
        "tracks": len(tracks),
        "full_tracks": sum(len(t["sightings"]) == len(cams) for t in tracks),
        "longest_track": max((len(t["sightings"]) for t in tracks), default=0),
        "lat_median": statistics.median(lat) if lat else float("nan"),
        "lat_p95": float(np.percentile(lat, 95)) if lat else float("nan"),
        "lat_p95_steady": float(np.percentile(lat_steady, 95)) if lat_steady else float("nan"),
        "lat_max": max(lat) if lat else float("nan"),
        "delivery_median": statistics.median(lis.wall) if lis.wall else float("nan"),
    }


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--cameras", type=int, default=20)
    ap.add_argument("--rate", type=float, default=20.0, help="detections per second over the whole chain")
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--batch-s", type=float, default=1.0, help="seconds of traffic per POST")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-kill", action="store_true", help="only the clean run")
    args = ap.parse_args()
    cams = camera_names(args.cameras)
    events = simulate_chain(args.cameras, args.rate / args.cameras, args.minutes * 60, SPACING, args.seed)
    print(
        f"{len(events)} detections from {args.cameras} cameras over {args.minutes:g} min "
        f"({len(events) / (args.minutes * 60):.1f} per second in total)"
    )
    runs = [("clean", None)] + ([] if args.no_kill else [("SIGKILL at 50 % + restart", 0.5)])
    res = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, kill in runs:
            res[name] = run_once(events, cams, args.batch_s, kill, Path(tmp) / name.split()[0])
    head = ["measure", *res, "target"]
    rows = [
        ("detections posted", "events", "{:d}", ""),
        ("POSTs", "posts", "{:d}", ""),
        ("posting wall time, s", "post_s", "{:.1f}", ""),
        ("detections per second taken", "events_per_s", "{:.0f}", ">= 20"),
        ("server restart, s", "restart_s", "{:.1f}", ""),
        ("detections needing a match", "needing_match", "{:d}", ""),
        ("assigned", "assigned", "{:d}", "all"),
        ("correct", "correct", "{:d}", ""),
        ("same matches as the batch run", "same_as_batch", "{}", "True"),
        ("matches differing from batch", "diff_vs_batch", "{:d}", "0"),
        ("delivered on the stream", "stream_delivered", "{:d}", ""),
        ("delivered twice", "stream_duplicates", "{:d}", "0"),
        ("decided twice", "decided_twice", "{:d}", "0"),
        ("tracks through all cameras", "full_tracks", "{:d}", ""),
        ("longest track, cameras", "longest_track", "{:d}", ""),
        ("latency median, s", "lat_median", "{:.3f}", ""),
        ("latency p95, s", "lat_p95", "{:.3f}", "<= 1"),
        ("latency p95 outside the restart, s", "lat_p95_steady", "{:.3f}", "<= 1"),
        ("latency max, s", "lat_max", "{:.3f}", ""),
        ("  of which stream delivery (median), s", "delivery_median", "{:.3f}", ""),
    ]
    table = [[label, *(fmt.format(r[key]) for r in res.values()), target] for label, key, fmt, target in rows]
    widths = [max(len(h), *(len(t[i]) for t in table)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for t in table:
        print("  ".join(c.ljust(w) for c, w in zip(t, widths)))
    print(f"load average (1 min): {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    ok = (
        all(
            r["assigned"] == r["needing_match"]
            and r["same_as_batch"]
            and r["decided_twice"] == 0
            and r["lat_p95_steady"] <= 1.0
            for r in res.values()
        )
        and res["clean"]["lat_p95"] <= 1.0
    )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(run(main))
