"""What the benchmarks share: paths, the ``--json PATH`` option, timing, tables, the
development galleries' known-pose cases, and the throw-away Redis and workers of the cluster
benchmarks.

Run a benchmark from the repository root as a module (``python -m bench.bench_fit``): the
package is installed editable, so nothing edits ``sys.path``; ``tests.app`` (the synthetic
shots some benchmarks render) resolves from the root. bench/README.md lists them all.

``--json PATH``: every benchmark takes it. Where a benchmark writes a report of its own there
(bench_real_fit, bench_verification, digests) that is the file; the others go through
``run(main)``, which writes ``{"bench", "argv", "wall_s", "exit", "tables", "values",
"stdout"}``: the tables printed with ``table``, the numbers given to ``record`` and every line
the benchmark printed.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import shutil
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_TABLES: list[dict] = []
_VALUES: dict[str, Any] = {}


def shared_data() -> Path:
    """The shared data folder: ``$VMATCH_SHARED_DATA``, else ``../shared/data`` beside the checkout."""
    return Path(os.environ.get("VMATCH_SHARED_DATA") or ROOT.parent / "shared" / "data")


def parser(doc: str | None) -> argparse.ArgumentParser:
    """The benchmark's argument parser (description: its docstring's first line) with ``--json``."""
    ap = argparse.ArgumentParser(description=(doc or "").splitlines()[0] if doc else None)
    ap.add_argument("--json", type=Path, default=None, metavar="PATH", help="also write the results here as JSON")
    return ap


def timed(fn: Callable[[], Any], repeat: int) -> tuple[Any, float]:
    """(the last call's result, median milliseconds of ``repeat`` calls)."""
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(1e3 * (time.perf_counter() - t0))
    return out, statistics.median(times)


def median_ms(fn: Callable[[], Any], repeat: int) -> float:
    """Median milliseconds of ``repeat`` calls of ``fn``."""
    return timed(fn, repeat)[1]


def table(title: str, head: list[str], rows: list[list[str]]) -> None:
    """Print a left-aligned table under ``title`` (and keep it for ``--json``)."""
    print(f"\n{title}")
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(head)]
    print("  ".join(h.ljust(w) for h, w in zip(head, widths)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)))
    _TABLES.append({"title": title, "head": list(head), "rows": [list(r) for r in rows]})


def record(**values: Any) -> None:
    """Numbers for the ``--json`` report (``values``), beside what is printed."""
    _VALUES.update(values)


class _Tee(io.TextIOBase):
    def __init__(self, out):
        self.out, self.buf = out, io.StringIO()

    def write(self, s: str) -> int:
        self.buf.write(s)
        return self.out.write(s)

    def flush(self) -> None:
        self.out.flush()


def run(main: Callable[[], Any]) -> Any:
    """Call the benchmark's ``main``; with ``--json PATH`` on the command line, also write its
    tables, recorded values and printed lines there. Returns what ``main`` returns."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--json", type=Path, default=None)
    path = pre.parse_known_args()[0].json
    if path is None:
        return main()
    tee, t0, rc = _Tee(sys.stdout), time.perf_counter(), None
    sys.stdout = tee
    try:
        rc = main()
    finally:
        sys.stdout = tee.out
        spec = getattr(sys.modules["__main__"], "__spec__", None)
        report = {
            "bench": spec.name if spec else Path(sys.argv[0]).stem,
            "argv": sys.argv[1:],
            "wall_s": round(time.perf_counter() - t0, 3),
            "exit": rc,
            "tables": _TABLES,
            "values": _VALUES,
            "stdout": tee.buf.getvalue().splitlines(),
        }
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(report, indent=1, default=str))
    return rc


# The development galleries at their known poses (bench_methods_cycles, bench_compact_fit, and
# the large galleries of bench_retrieval).


def load_cases(root: Path, limit_per_vehicle: int | None = None) -> list[dict]:
    """(file, vehicle, template id, Pose, intrinsics fx/fy/cx/cy) per manifest image."""
    from engine.core.camera import Intrinsics, Pose

    man = json.loads((root / "manifest.json").read_text())
    category = {v["vehicle_id"]: v["category"] for v in man["vehicles"]}
    cases, seen = [], {}
    for rec in man["images"]:
        vid = rec["vehicle_id"]
        seen[vid] = seen.get(vid, 0) + 1
        if limit_per_vehicle is not None and seen[vid] > limit_per_vehicle:
            continue
        k = rec["intrinsics"]
        cases.append(
            {
                "file": root / rec["file"],
                "vehicle": vid,
                "model": category[vid],
                "pose": Pose(np.array(rec["pose"]["R"], float), np.array(rec["pose"]["t"], float)),
                "K": Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], rec["width"], rec["height"]),
            }
        )
    return cases


def fit_cases(cases: list[dict], cache: Path | None = None) -> list:
    """One known-pose fit per case (``Fit.dumps`` kept under ``cache`` when given)."""
    from engine.core.imageio import read_image
    from engine.matching.fit import Fit, fit_image
    from engine.templates.registry import get_template

    fits = []
    for c in cases:
        path = None if cache is None else cache / (Path(c["file"]).stem + ".npz")
        if path is not None and path.exists():
            fits.append(Fit.loads(path.read_bytes(), template=get_template(c["model"])))
            continue
        img = read_image(c["file"], "visible")
        f = fit_image(img, "visible", intrinsics=c["K"], model=c["model"], pose=c["pose"])
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(f.dumps())
        fits.append(f)
    return fits


def distance_matrix(
    fits: list, method: str, compare: str = "rerendered", references=None, score=None, **options
) -> tuple[np.ndarray, float]:
    """D[target i, reference j] (diagonal NaN) and the median ms of one target's row;
    ``references`` (default: the fits) in another form, scored by ``score(target, refs)``."""
    from engine.matching.match import nmd_against_many

    n = len(fits)
    refs = fits if references is None else references
    score = score or (lambda t, r: nmd_against_many(t, r, method, compare, **options))
    D = np.full((n, n), np.nan)
    times = []
    for i in range(n):
        js = [j for j in range(n) if j != i]
        t0 = time.perf_counter()
        D[i, js] = score(fits[i], [refs[j] for j in js])
        times.append(1e3 * (time.perf_counter() - t0))
    return D, statistics.median(times)


def nearest_neighbour_rate(D: np.ndarray, labels: list[str]) -> float:
    """Share of rows whose lowest off-diagonal entry has the row's label (inf/NaN never win)."""
    D = np.where(np.isfinite(D), D, np.inf)
    np.fill_diagonal(D, np.inf)
    lab = np.asarray(labels)
    return float(np.mean(lab[np.argmin(D, axis=1)] == lab))


# The cluster benchmarks (bench_jobs, bench_cluster): a throw-away Redis, queue workers, and
# the templates and colours of their synthetic shots.

COLOURS = [(0.7, 0.12, 0.1), (0.12, 0.25, 0.7), (0.8, 0.8, 0.78), (0.15, 0.15, 0.16), (0.2, 0.55, 0.25)]
MODELS = ["compact", "sedan", "pickup", "suv", "truck"]


def start_redis(folder: Path) -> tuple[subprocess.Popen, str]:
    """A throw-away redis-server on a free port (no persistence); returns it and its URL."""
    from tests.app.live import free_port

    if shutil.which("redis-server") is None:
        sys.exit("bench: redis-server is missing (apt-get install redis-server)")
    port = free_port()
    proc = subprocess.Popen(
        ["redis-server", "--port", str(port), "--bind", "127.0.0.1", "--save", "", "--appendonly", "no"]
        + ["--dir", str(folder)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    import redis

    client = redis.Redis(port=port)
    for _ in range(100):
        try:
            client.ping()
            return proc, f"redis://127.0.0.1:{port}/0"
        except redis.ConnectionError:
            time.sleep(0.05)
    sys.exit("bench: redis-server did not start")


def start_workers(env: dict, folder: Path) -> list[subprocess.Popen]:
    """Two ``vmatch worker`` processes: ``w1`` on queues one and two, ``w2`` on two only."""
    procs = []
    for name, queues in (("w1", "one,two"), ("w2", "two")):
        log = open(folder / f"{name}.log", "ab")
        cmd = [sys.executable, "-m", "app", "worker", "--name", f"{name}@bench", "--also-queues", queues]
        procs.append(
            subprocess.Popen(
                [*cmd, "--log-level", "warning"],
                cwd=ROOT,
                env={**os.environ, **env},
                stdout=log,
                stderr=subprocess.STDOUT,
            )
        )
        log.close()
    return procs


def stop_all(procs: list[subprocess.Popen]) -> None:
    """SIGTERM each process (in order: the broker last), then wait; kill what does not end."""
    for p in procs:
        p.terminate()
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.kill()
