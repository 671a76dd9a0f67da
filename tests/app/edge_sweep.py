"""The edge-value sweep of every HTTP operation (issue #23): each query parameter, form field
and numeric JSON leaf sent +-1e308, NaN, +-inf, 2^63, -2^63 - 1, 1e400, 0 and -1 (100,000-deep
JSON nesting for JSON bodies and form fields), the other fields valid (a real 256 x 192 photo
for image parts, a created gallery and tunnel for path ids). Used by
tests/app/api/test_edge_sweep.py (SQLite and PostgreSQL) and bench/fuzz_api.py (a served app).
"""

from __future__ import annotations

import copy
import json
import re
import time

import httpx

EDGE = ["1e308", "-1e308", "NaN", "Infinity", "-Infinity", str(2**63), str(-(2**63) - 1), "1e400", "0", "-1"]
DEEP = "[" * 100_000
SIG = [[0.5] * 20] * 4
SIGD = {"vertical": [0.5] * 20, "horizontal": [0.5] * 20, "diagonal": [0.5] * 20, "antidiagonal": [0.5] * 20}
BODIES = {
    ("post", "/v1/galleries"): {"name": "fuzz", "spectrum": "visible"},
    ("post", "/v1/handover"): {
        "camera_distance_m": 500,
        "v_min_kmh": 40,
        "v_max_kmh": 130,
        "speed_tolerance": 0.3,
        "directions": 4,
        "templates": [{"id": "t", "t_enter": 30.0, "speed_kmh": 80, "signature": SIGD}],
        "candidates": [{"id": "c", "t_exit": 8.0, "signature": SIGD}],
    },
    ("post", "/v1/tunnels"): {
        "name": "fuzz",
        "cameras": [{"id": "c1", "position_m": 0}, {"id": "c2", "position_m": 500}],
        "v_min_kmh": 40,
        "v_max_kmh": 130,
        "directions": 4,
        "step_s": 1.0,
    },
    ("post", "/v1/tunnels/{tunnel_id}/events"): {
        "events": [
            {"camera": "c1", "id": "a", "t": 10.0, "signature": SIG, "size_px": [60, 40], "grey_quantiles": [0.1] * 10},
            {"camera": "c2", "id": "a", "t": 32.5, "speed_kmh": 80, "signature": SIG},
        ],
        "heartbeats": [{"camera": "c1", "t": 40.0}, {"camera": "c2", "t": 40.0}],
    },
    ("put", "/v1/calibrations/{spectrum}"): {
        "spectrum": "visible",
        "methods": {"full": {"a": 1, "b": -2, "gamma": 1, "prior": 0.5}},
        "thresholds": {"same": 0.8, "different": 0.2},
    },
}


def numeric_paths(obj, path=()):
    """Paths to every number in a JSON body (dict keys and list indices)."""
    if isinstance(obj, bool):
        return
    if isinstance(obj, (int, float)):
        yield path
    elif isinstance(obj, dict):
        for k, v in obj.items():
            yield from numeric_paths(v, (*path, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj[:2]):  # the first two elements stand for the rest
            yield from numeric_paths(v, (*path, i))


def with_raw(body, path, raw: str) -> str:
    """The body as JSON text with the number at ``path`` replaced by the raw token ``raw``."""
    b = copy.deepcopy(body)
    cur = b
    for p in path[:-1]:
        cur = cur[p]
    cur[path[-1]] = "@@EDGE@@"
    return json.dumps(b).replace('"@@EDGE@@"', raw)


def photo() -> bytes:
    from tests.app.conftest import render_shot

    return render_shot().png


class Sweep:
    def __init__(self, url: str) -> None:
        self.url, self.n, self.bad, self.slow, self.max_s = url, 0, [], [], 0.0
        self.client = httpx.Client(timeout=60)

    def send(self, method: str, path: str, label: str, **kw) -> None:
        t0 = time.perf_counter()
        try:
            r = self.client.request(method, self.url + path, **kw)
            code = r.status_code
        except httpx.TimeoutException:
            code = -1
        dt = time.perf_counter() - t0
        self.n += 1
        self.max_s = max(self.max_s, dt)
        if code >= 500 or code < 0:
            self.bad.append((method, path, label, code))
        if dt > 30:
            self.slow.append((method, path, label, round(dt, 1)))


def sweep(url: str, schema: dict) -> Sweep:
    sw = Sweep(url)
    png = photo()
    gid = sw.client.post(f"{url}/v1/galleries", json={"name": "sweep"}).json()["id"]
    tid = sw.client.post(f"{url}/v1/tunnels", json=BODIES[("post", "/v1/tunnels")]).json()["id"]
    ids = {
        "gallery_id": gid,
        "tunnel_id": tid,
        "spectrum": "visible",
        "camera": "c1",
        "label": "a",
        "name": "x",
        "image_id": "nope",
        "job_id": "nope",
        "path": "x",
    }
    for path, item in schema["paths"].items():
        for method, op in item.items():
            concrete = re.sub(r"\{(\w[\w-]*)\}", lambda m: ids.get(m.group(1), "x"), path)
            stream = path.endswith("/stream")
            for prm in op.get("parameters", []):
                if prm["in"] not in ("query", "header"):
                    continue
                for v in EDGE:
                    kw = {"params": {prm["name"]: v}} if prm["in"] == "query" else {"headers": {prm["name"]: v}}
                    if stream:  # read the head of the stream only
                        t0 = time.perf_counter()
                        with sw.client.stream(method.upper(), url + concrete, timeout=30, **kw) as r:
                            code = r.status_code
                        sw.n += 1
                        sw.max_s = max(sw.max_s, time.perf_counter() - t0)
                        if code >= 500:
                            sw.bad.append((method, path, f"{prm['name']}={v}", code))
                    else:
                        sw.send(method.upper(), concrete, f"{prm['name']}={v}", **kw)
            content = op.get("requestBody", {}).get("content", {})
            if "multipart/form-data" in content:
                ref = content["multipart/form-data"]["schema"]["$ref"].split("/")[-1]
                props = schema["components"]["schemas"][ref]["properties"]
                files = [
                    k
                    for k, p in props.items()
                    if p.get("format") == "binary"
                    or p.get("items", {}).get("format") == "binary"
                    or p.get("contentMediaType")
                ]
                fields = [k for k in props if k not in files]
                for f in fields:
                    for v in [*EDGE, ",".join(["1e308"] * 4), "1e308,0,1e308,10", DEEP]:
                        sw.send(
                            method.upper(),
                            concrete,
                            f"{f}={v[:20]}",
                            files=[(k, ("p.png", png, "image/png")) for k in files],
                            data={f: v},
                        )
            if "application/json" in content:
                body = BODIES.get((method, path))
                if body is None:
                    continue
                sw.send(method.upper(), concrete, "deep", content=DEEP, headers={"Content-Type": "application/json"})
                for leaf in numeric_paths(body):
                    for v in EDGE:
                        sw.send(
                            method.upper(),
                            concrete,
                            f"{'.'.join(map(str, leaf))}={v}",
                            content=with_raw(body, leaf, v),
                            headers={"Content-Type": "application/json"},
                        )
    return sw
