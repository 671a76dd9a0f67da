"""Memory and fairness of a real server under large images and load (issue #23's targets).

    .venv/bin/python -m bench.bench_hostile [--skip-memory] [--skip-load] [--n 16] [--json PATH]

Each scenario starts a fresh ``vmatch serve`` on 127.0.0.1 (its own data folder) and reads the
server process's peak resident memory from ``/proc/<pid>/status`` (VmHWM).

Memory (targets: one 40 MP JPEG fit <= 1.0 GB peak, four at once <= 2.0 GB):
  1. one ``POST /v1/fit`` of a 7300 x 5475 JPEG (39.97 MP, under the 40 MP cap) with its box;
  2. four of them at once;
  3. for comparison, one with ``VMATCH_FIT_MAX_SIDE=8192`` (the image fitted at full size, as
     before reduced decoding).

Load (targets: 16 concurrent matches of 320 x 240 images against a default server all 200 or
503 with Retry-After, none 5xx; with 2 fit slots and room for all in the queue, the first
answer within 2x one match alone, answers in arrival order):
  4. one match alone (the reference time), then 16 sent 50 ms apart to a default server;
  5. the same 16 to a server with ``VMATCH_FIT_QUEUE_DEPTH=16``: each request's queue wait
     (the ``X-Queue-Wait-Ms`` header) and service time, in arrival order.
"""

from __future__ import annotations

import statistics
import tempfile
import threading
import time
from pathlib import Path

import cv2
import httpx
import numpy as np

from bench.common import parser, record, run, shared_data, table
from tests.app.live import free_port, start_serve


def status_mb(pid: int, key: str = "VmHWM") -> float:
    """A memory figure of ``/proc/<pid>/status`` in MB: VmHWM the peak resident size, VmRSS now."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{key}:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Server:
    """A fresh ``vmatch serve`` with extra settings (context manager)."""

    def __init__(self, env: dict | None = None) -> None:
        self.env = {"VMATCH_PRELOAD_FITS": "false", **(env or {})}

    def __enter__(self) -> Server:
        self.tmp = tempfile.TemporaryDirectory(prefix="vmatch-bench-")
        self.port = free_port()
        self.proc = start_serve(
            Path(self.tmp.name) / "data", self.port, self.env, log_path=Path(self.tmp.name) / "server.log"
        )
        self.url = f"http://127.0.0.1:{self.port}"
        return self

    def __exit__(self, *exc) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except Exception:
            self.proc.kill()
        self.tmp.cleanup()


def big_jpeg(tmp: Path) -> tuple[bytes, str]:
    """A 7300 x 5475 JPEG of a real development car (apollo-dev a1_0 scaled 11.4x, with grain),
    and its box scaled alike."""
    import json

    root = shared_data() / "apollo-dev" / "galleries"
    im = cv2.imread(str(root / "a1" / "a1_0.png"))
    box = json.loads((root / "boxes.json").read_text())["a1/a1_0.png"]
    s = 7300 / im.shape[1]
    big = cv2.resize(im, (7300, 5475), interpolation=cv2.INTER_CUBIC)
    grain = np.random.default_rng(0).integers(-6, 7, big.shape, dtype=np.int16)
    big = np.clip(big.astype(np.int16) + grain, 0, 255).astype(np.uint8)
    ok, buf = cv2.imencode(".jpg", big, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return buf.tobytes(), ",".join(f"{v * s:.1f}" for v in box)


def fit_big(url: str, data: bytes, box: str) -> httpx.Response:
    return httpx.post(
        f"{url}/v1/fit", files=[("image", ("big.jpg", data, "image/jpeg"))], data={"bbox": box}, timeout=600
    )


def memory(rows: list) -> None:
    data, box = big_jpeg(Path(tempfile.gettempdir()))
    for label, n, env, limit in (
        ("one 40 MP JPEG fit", 1, {}, 1000.0),
        ("four at once", 4, {}, 2000.0),
        ("one, fitted at full size (FIT_MAX_SIDE 8192)", 1, {"VMATCH_FIT_MAX_SIDE": "8192"}, None),
    ):
        with Server(env) as srv:
            base = status_mb(srv.proc.pid, "VmRSS")
            t0 = time.perf_counter()
            answers: list = [None] * n
            threads = [
                threading.Thread(target=lambda k=k: answers.__setitem__(k, fit_big(srv.url, data, box)))
                for k in range(n)
            ]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
            wall = time.perf_counter() - t0
            peak = status_mb(srv.proc.pid)
            codes = sorted({a.status_code for a in answers})
        verdict = "" if limit is None else ("ok" if peak <= limit else "OVER")
        rows.append(
            [
                label,
                f"{base:.0f}",
                f"{peak:.0f}",
                "-" if limit is None else f"{limit:.0f}",
                verdict,
                f"{wall:.1f}",
                ",".join(map(str, codes)),
            ]
        )
        record(**{f"memory_peak_mb_{n}_{env.get('VMATCH_FIT_MAX_SIDE', 'default')}": round(peak, 1)})


def shots() -> tuple[bytes, bytes]:
    """Two 320 x 240 photos of one development car (apollo-dev a2_0 and a2_1, resized)."""
    root = shared_data() / "apollo-dev" / "galleries" / "a2"
    out = []
    for name in ("a2_0.png", "a2_1.png"):
        im = cv2.resize(cv2.imread(str(root / name)), (320, 240), interpolation=cv2.INTER_AREA)
        out.append(cv2.imencode(".png", im)[1].tobytes())
    return out[0], out[1]


def match(url: str, a: bytes, b: bytes) -> tuple[httpx.Response, float, float]:
    t0 = time.perf_counter()
    r = httpx.post(
        f"{url}/v1/match",
        files=[("reference", ("a.png", a, "image/png")), ("target", ("b.png", b, "image/png"))],
        timeout=900,
    )
    return r, t0, time.perf_counter()


def burst(url: str, a: bytes, b: bytes, n: int) -> list:
    out: list = [None] * n
    threads = []
    for k in range(n):
        th = threading.Thread(target=lambda k=k: out.__setitem__(k, match(url, a, b)))
        th.start()
        threads.append(th)
        time.sleep(0.05)  # arrival order = k
    for th in threads:
        th.join()
    return out


def load(n: int) -> None:
    a, b = shots()
    with Server() as srv:
        match(srv.url, a, b)  # warm: templates, GL context, caches
        r, t0, t1 = match(srv.url, a, b)
        alone = t1 - t0
        res = burst(srv.url, a, b, n)
    codes = [r.status_code for r, _, _ in res]
    busy = [r for r, _, _ in res if r.status_code == 503]
    table(
        f"{n} concurrent matches, default server (2 slots, queue 8); one alone {alone:.1f} s",
        ["answers", "count"],
        [
            ["200", str(codes.count(200))],
            ["503 with Retry-After", str(sum("retry-after" in r.headers for r in busy))],
            ["5xx other than 503", str(sum(c >= 500 and c != 503 for c in codes))],
            ["other", str(sum(c not in (200, 503) and c < 500 for c in codes))],
        ],
    )
    record(alone_s=round(alone, 2), default_codes=codes)
    with Server({"VMATCH_FIT_QUEUE_DEPTH": str(n)}) as srv:
        match(srv.url, a, b)
        res = burst(srv.url, a, b, n)
    t_first_sent = min(t0 for _, t0, _ in res)
    rows, finish = [], []
    for k, (r, t0, t1) in enumerate(res):
        wait = float(r.headers.get("x-queue-wait-ms", "nan")) / 1e3
        rows.append(
            [
                str(k),
                str(r.status_code),
                f"{t0 - t_first_sent:.2f}",
                f"{wait:.1f}",
                f"{t1 - t0 - wait:.1f}",
                f"{t1 - t0:.1f}",
            ]
        )
        finish.append(t1)
    order = [k for k, _ in sorted(enumerate(finish), key=lambda kv: kv[1])]
    first = min(t1 - t0 for _, t0, t1 in res)
    table(
        f"{n} matches, 2 slots, queue {n}: wait and service per request, in arrival order",
        ["arrival", "status", "sent at s", "queue wait s", "service s", "total s"],
        rows,
    )
    in_order = all(finish[order[i]] <= finish[order[i + 1]] for i in range(len(order) - 1)) and all(
        order[i] // 2 <= order[i + 1] // 2 for i in range(len(order) - 1)
    )
    table(
        "fairness",
        ["figure", "value", "target"],
        [
            ["first answer / one alone", f"{first / alone:.2f}", "<= 2.0"],
            ["answer order (by finish time)", " ".join(map(str, order)), "arrival order, two at a time"],
            ["median total s", f"{statistics.median(t1 - t0 for _, t0, t1 in res):.1f}", ""],
            ["all 200", str(all(r.status_code == 200 for r, _, _ in res)), "True"],
        ],
    )
    record(first_over_alone=round(first / alone, 3), order=order, in_order=in_order)


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--skip-memory", action="store_true")
    ap.add_argument("--skip-load", action="store_true")
    ap.add_argument("--n", type=int, default=16, help="concurrent matches")
    args = ap.parse_args()
    if not args.skip_memory:
        rows: list = []
        memory(rows)
        table(
            "peak resident memory of the server (MB)",
            ["scenario", "at start", "peak", "limit", "", "wall s", "answers"],
            rows,
        )
    if not args.skip_load:
        load(args.n)
    return 0


if __name__ == "__main__":
    raise SystemExit(run(main))
