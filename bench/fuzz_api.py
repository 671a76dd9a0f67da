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

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx

from bench.common import parser, record, run, table
from tests.app.edge_sweep import sweep
from tests.app.live import free_port, start_serve


def schemathesis_run(url: str, examples: int, max_time: int, report: Path) -> tuple[int, str]:
    cmd = [
        str(Path(sys.executable).with_name("schemathesis")),
        "run",
        f"{url}/openapi.json",
        "--checks",
        "not_a_server_error",
        "--max-examples",
        str(examples),
        "--request-timeout",
        "30",
        "--max-response-time",
        "30",
        "--workers",
        "1",
        "--no-shrink",
        "--mode",
        "all",
        "--exclude-path-regex",
        "/stream$",
        "--max-time",
        str(max_time),
        "--suppress-health-check",
        "all",
        "--generation-database",
        "none",
        "--report",
        "ndjson",
        "--report-ndjson-path",
        str(report),
        "--no-color",
    ]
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
    table(
        "edge sweep",
        ["figure", "value"],
        [
            ["requests", str(sw.n)],
            ["5xx or no answer", str(len(sw.bad))],
            ["over 30 s", str(len(sw.slow))],
            ["slowest s", f"{sw.max_s:.2f}"],
            ["wall s", f"{sweep_s:.0f}"],
            ["server tracebacks", str(tracebacks)],
        ],
    )
    for b in sw.bad[:20]:
        print("  5xx:", *b)
    if not args.skip_schemathesis:
        print(st_out)
        if counts:
            table(
                "schemathesis cases per operation",
                ["operation", "cases"],
                [[k, str(v)] for k, v in sorted(counts.items())],
            )
    record(
        sweep_requests=sw.n,
        sweep_5xx=len(sw.bad),
        sweep_over_30s=len(sw.slow),
        tracebacks=tracebacks,
        schemathesis_exit=st_rc,
        cases=counts,
    )
    return 0 if not sw.bad and not sw.slow and tracebacks == 0 and st_rc in (None, 0) else 1


if __name__ == "__main__":
    raise SystemExit(run(main))
