"""Fuzz every HTTP operation of a real server: schemathesis' generated cases, then a sweep of
numeric edge values through every field (issue #23: 0 answers of 5xx, 0 requests over 30 s).

    .venv/bin/python -m bench.fuzz_api [--examples 1000] [--max-time 1500] [--skip-schemathesis] [--json PATH]

1. ``schemathesis run`` against ``vmatch serve`` on 127.0.0.1 (fresh data folder): examples,
   coverage, fuzzing and stateful phases, up to ``--examples`` cases per operation, valid and
   invalid data, checks ``not_a_server_error``, each request limited to 30 s. The SSE stream
   (``GET /v1/tunnels/{id}/stream``) is left to the sweep: it is open-ended by design.
2. The edge sweep: every query parameter, form field and numeric JSON leaf of every operation
   is sent each of +-1e308, NaN, +-inf, 2^63, -2^63 - 1, 1e400, 0, -1 (and 100,000-deep JSON
   nesting for JSON bodies and the pose field), the other fields valid (a real 256 x 192 photo
   for image parts, a created gallery and tunnel for path ids). Any 5xx, any answer slower than
   30 s, and any traceback in the server's log fail the run.
"""

from __future__ import annotations

import copy
import json
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from bench.common import parser, record, run, table
from tests.app.live import free_port, start_serve

EDGE = ["1e308", "-1e308", "NaN", "Infinity", "-Infinity", str(2**63), str(-(2**63) - 1), "1e400", "0", "-1"]
DEEP = "[" * 100_000
SIG = [[0.5] * 20] * 4
SIGD = {"vertical": [0.5] * 20, "horizontal": [0.5] * 20, "diagonal": [0.5] * 20, "antidiagonal": [0.5] * 20}
BODIES = {
    ("post", "/v1/galleries"): {"name": "fuzz", "spectrum": "visible"},
    ("post", "/v1/handover"): {"camera_distance_m": 500, "v_min_kmh": 40, "v_max_kmh": 130, "speed_tolerance": 0.3,
                               "directions": 4,
                               "templates": [{"id": "t", "t_enter": 30.0, "speed_kmh": 80, "signature": SIGD}],
                               "candidates": [{"id": "c", "t_exit": 8.0, "signature": SIGD}]},
    ("post", "/v1/tunnels"): {"name": "fuzz",
                              "cameras": [{"id": "c1", "position_m": 0}, {"id": "c2", "position_m": 500}],
                              "v_min_kmh": 40, "v_max_kmh": 130, "directions": 4, "step_s": 1.0},
    ("post", "/v1/tunnels/{tunnel_id}/events"): {
        "events": [{"camera": "c1", "id": "a", "t": 10.0, "signature": SIG, "size_px": [60, 40],
                    "grey_quantiles": [0.1] * 10},
                   {"camera": "c2", "id": "a", "t": 32.5, "speed_kmh": 80, "signature": SIG}],
        "heartbeats": [{"camera": "c1", "t": 40.0}, {"camera": "c2", "t": 40.0}]},
    ("put", "/v1/calibrations/{spectrum}"): {"spectrum": "visible", "methods": {"full": {"a": 1, "b": -2, "gamma": 1,
                                                                                          "prior": 0.5}},
                                             "thresholds": {"same": 0.8, "different": 0.2}},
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
    ids = {"gallery_id": gid, "tunnel_id": tid, "spectrum": "visible", "camera": "c1", "label": "a", "name": "x",
           "image_id": "nope", "job_id": "nope", "path": "x"}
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
                files = [k for k, p in props.items() if p.get("format") == "binary" or
                         p.get("items", {}).get("format") == "binary" or p.get("contentMediaType")]
                fields = [k for k in props if k not in files]
                for f in fields:
                    for v in [*EDGE, ",".join(["1e308"] * 4), "1e308,0,1e308,10", DEEP]:
                        sw.send(method.upper(), concrete, f"{f}={v[:20]}",
                                files=[(k, ("p.png", png, "image/png")) for k in files], data={f: v})
            if "application/json" in content:
                body = BODIES.get((method, path))
                if body is None:
                    continue
                sw.send(method.upper(), concrete, "deep", content=DEEP, headers={"Content-Type": "application/json"})
                for leaf in numeric_paths(body):
                    for v in EDGE:
                        sw.send(method.upper(), concrete, f"{'.'.join(map(str, leaf))}={v}",
                                content=with_raw(body, leaf, v), headers={"Content-Type": "application/json"})
    return sw


def schemathesis_run(url: str, examples: int, max_time: int, report: Path) -> tuple[int, str]:
    cmd = [str(Path(sys.executable).with_name("schemathesis")), "run", f"{url}/openapi.json",
           "--checks", "not_a_server_error", "--max-examples", str(examples), "--request-timeout", "30",
           "--max-response-time", "30", "--workers", "1", "--no-shrink", "--mode", "all",
           "--exclude-path-regex", "/stream$", "--max-time", str(max_time), "--suppress-health-check", "all",
           "--generation-database", "none", "--report", "ndjson", "--report-ndjson-path", str(report), "--no-color"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    return p.returncode, p.stdout[-6000:]


def cases_per_operation(report: Path) -> dict:
    """Test cases schemathesis sent, per operation (from its NDJSON events)."""
    counts: dict = {}
    if not report.is_file():
        return counts
    for line in report.read_text().splitlines():
        if '"ScenarioFinished"' not in line and '"scenario_finished"' not in line.lower():
            continue
        try:
            ev = json.loads(line)
        except ValueError:
            continue
        ev = next(iter(ev.values())) if len(ev) == 1 and isinstance(next(iter(ev.values())), dict) else ev
        label = ev.get("label") or ev.get("recorder", {}).get("label")
        cases = ev.get("recorder", {}).get("cases", {})
        if label:
            counts[label] = counts.get(label, 0) + len(cases)
    return counts


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--examples", type=int, default=1000)
    ap.add_argument("--max-time", type=int, default=1500, help="seconds for the schemathesis run")
    ap.add_argument("--skip-schemathesis", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="vmatch-fuzz-") as tmp:
        port = free_port()
        log = Path(tmp) / "server.log"
        proc = start_serve(Path(tmp) / "data", port, {"VMATCH_PRELOAD_FITS": "false"}, log_path=log)
        url = f"http://127.0.0.1:{port}"
        try:
            schema = httpx.get(f"{url}/openapi.json").json()
            t0 = time.perf_counter()
            sw = sweep(url, schema)
            sweep_s = time.perf_counter() - t0
            st_rc, st_out, counts = None, "", {}
            if not args.skip_schemathesis:
                report = Path(tmp) / "events.ndjson"
                st_rc, st_out = schemathesis_run(url, args.examples, args.max_time, report)
                counts = cases_per_operation(report)
        finally:
            proc.terminate()
            proc.wait(timeout=60)
            out = log.read_text(errors="replace")
            keep = Path(tempfile.gettempdir()) / "vmatch-fuzz-server.log"
            keep.write_text(out)
        tracebacks = out.count("Traceback (most recent call last)")
        print(f"server log: {keep} ({len(out.splitlines())} lines)")
    table("edge sweep", ["figure", "value"],
          [["requests", str(sw.n)], ["5xx or no answer", str(len(sw.bad))], ["over 30 s", str(len(sw.slow))],
           ["slowest s", f"{sw.max_s:.2f}"], ["wall s", f"{sweep_s:.0f}"], ["server tracebacks", str(tracebacks)]])
    for b in sw.bad[:20]:
        print("  5xx:", *b)
    if not args.skip_schemathesis:
        print(st_out)
        if counts:
            table("schemathesis cases per operation", ["operation", "cases"],
                  [[k, str(v)] for k, v in sorted(counts.items())])
    record(sweep_requests=sw.n, sweep_5xx=len(sw.bad), sweep_over_30s=len(sw.slow), tracebacks=tracebacks,
           schemathesis_exit=st_rc, cases=counts)
    return 0 if not sw.bad and not sw.slow and tracebacks == 0 and st_rc in (None, 0) else 1


if __name__ == "__main__":
    raise SystemExit(run(main))
