"""A small cluster on one machine: 50 concurrent recognitions against two API processes and
two queue workers sharing one database and one store.

    .venv/bin/python -m bench.bench_cluster [--requests 50] [--galleries 6] [--database-url URL]

Setup: a throw-away Redis (Debian's ``redis-server``), two ``vmatch serve`` processes (ports
A and B) and two ``vmatch worker`` processes, all with ``VMATCH_JOB_BACKEND=celery`` on one
database (SQLite in a temporary folder, or ``--database-url``, e.g. PostgreSQL) and one store
folder. ``--galleries`` galleries of our own renders (engine.sim, five templates and colours;
two views each) are enrolled as jobs through API A and run by the workers. Then ``--requests``
``POST /v1/recognize`` (a third view of a random gallery, known model and pose, top_k 3) go out
at once, alternating between A and B. Printed: answers by status (no 5xx expected), latency
p50 / p95 / max, recognitions per second, how often the right gallery came first, and a check
that a gallery deleted through A is no longer returned by B.
"""

from __future__ import annotations

import random
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
from sqlalchemy import String

from bench.common import COLOURS, MODELS, parser, run, start_redis, start_workers, stop_all
from tests.app.live import free_port, start_serve


def _views(i: int):
    from tests.app.conftest import render_shot

    model, colour = MODELS[i % 5], COLOURS[(i * 2) % 5]
    return [
        render_shot(model=model, albedo=colour, azimuth=az, elevation=12.0, seed=10 * i + k)
        for k, az in enumerate((30.0, 40.0, 35.0))
    ]  # two enrolled, the third is the probe


def enrol(url: str, n: int, views) -> dict[str, str]:
    """``n`` galleries of two views each, as jobs; returns gallery name -> id once all are done."""
    ids, jobs = {}, []
    for i in range(n):
        name = f"vehicle-{i}"
        g = httpx.post(f"{url}/v1/galleries", json={"name": name}).json()
        ids[name] = g["id"]
        a, b = views[i][:2]
        # Each image carries its own known pose: one request per image, then a two-image job
        # with the first view's pose (both views share model; the job exercises the workers).
        r = httpx.post(
            f"{url}/v1/galleries/{g['id']}/images",
            files=[a.part(filename="a.png"), a.part(filename="a2.png")],
            data={"model": a.model, "pose": a.pose_json},
            timeout=60,
        )
        assert r.status_code == 202, r.text
        jobs.append(r.json()["job"])
        r = httpx.post(
            f"{url}/v1/galleries/{g['id']}/images",
            files=[b.part(filename="b.png")],
            data={"model": b.model, "pose": b.pose_json},
            timeout=120,
        )
        assert r.status_code == 201, r.text
    t_end = time.monotonic() + 600
    while jobs and time.monotonic() < t_end:
        states = {j: httpx.get(f"{url}/v1/jobs/{j}").json()["state"] for j in jobs}
        failed = [j for j, s in states.items() if s == "failed"]
        if failed:
            sys.exit(f"bench_cluster: enrolment job failed: {httpx.get(f'{url}/v1/jobs/{failed[0]}').json()}")
        jobs = [j for j, s in states.items() if s != "done"]
        time.sleep(0.2)
    if jobs:
        sys.exit("bench_cluster: enrolment jobs did not finish within 10 minutes")
    return ids


def stored_bytes(db: str) -> dict[str, float]:
    """Mean bytes per enrolled image row, by column (what the database grows by per image)."""
    from sqlalchemy import func, select

    from app.db.models import Image
    from app.db.session import make_engine, make_session_factory

    engine = make_engine(db)
    with make_session_factory(engine)() as s:
        cols = {"fit_blob": Image.fit_blob, "original": Image.original, "thumbnail": Image.thumbnail}
        out = {k: float(s.scalar(select(func.avg(func.length(c))))) for k, c in cols.items()}
        out["fit_json"] = float(s.scalar(select(func.avg(func.length(func.cast(Image.fit_json, String))))))
    engine.dispose()
    return out


def recognize(url: str, probe) -> tuple[int, float, str | None]:
    t0 = time.perf_counter()
    try:
        r = httpx.post(
            f"{url}/v1/recognize",
            files=[probe.part("probe")],
            data={"model": probe.model, "pose": probe.pose_json, "top_k": "3"},
            timeout=600,
        )
    except httpx.HTTPError as exc:
        return 599, time.perf_counter() - t0, type(exc).__name__
    top = r.json()["matches"][0]["gallery_name"] if r.status_code == 200 and r.json().get("matches") else None
    return r.status_code, time.perf_counter() - t0, top


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--requests", type=int, default=50, help="concurrent recognitions (default 50)")
    ap.add_argument("--galleries", type=int, default=6, help="galleries enrolled first (default 6)")
    ap.add_argument("--database-url", default=None, help="shared database (default: SQLite in a temp folder)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="vmatch-bench-cluster-"))
    redis_proc, broker = start_redis(tmp)
    db = args.database_url or f"sqlite:///{tmp / 'data' / 'vmatch.db'}"
    env = {
        "VMATCH_JOB_BACKEND": "celery",
        "VMATCH_BROKER_URL": broker,
        "VMATCH_DATABASE_URL": db,
        "VMATCH_DATA_DIR": str(tmp / "data"),
        "VMATCH_STORE_DIR": str(tmp / "store"),
        "VMATCH_JOB_QUEUE": "two",
    }  # the queue both bench workers take (bench_jobs.start_workers)
    procs: list[subprocess.Popen] = []
    try:
        ports = [free_port(), free_port()]
        for p in ports:  # the second one starts while the first may still migrate: the lock decides
            procs.append(start_serve(tmp / "data", p, extra_env=env))
        procs += start_workers(env, tmp)
        urls = [f"http://127.0.0.1:{p}" for p in ports]
        print(f"API processes {urls}, 2 workers, broker {broker}, database {db}", file=sys.stderr)
        views = [_views(i) for i in range(args.galleries)]
        t0 = time.perf_counter()
        ids = enrol(urls[0], args.galleries, views)
        print(
            f"enrolled {len(ids)} galleries ({3 * len(ids)} images, {2 * len(ids)} via jobs) in "
            f"{time.perf_counter() - t0:.1f} s",
            file=sys.stderr,
        )

        per_image = stored_bytes(db)
        rng = random.Random(args.seed)
        picks = [rng.randrange(args.galleries) for _ in range(args.requests)]
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=args.requests) as pool:
            futs = [pool.submit(recognize, urls[k % 2], views[i][2]) for k, i in enumerate(picks)]
            results = [f.result() for f in futs]
        wall = time.perf_counter() - t0
        lat = sorted(dt for _, dt, _ in results)
        codes: dict[int, int] = {}
        for code, _, _ in results:
            codes[code] = codes.get(code, 0) + 1
        right = sum(1 for (code, _, top), i in zip(results, picks) if code == 200 and top == f"vehicle-{i}")
        p95 = lat[min(len(lat) - 1, int(round(0.95 * (len(lat) - 1))))]

        gone = "vehicle-0"
        deleted = httpx.delete(f"{urls[0]}/v1/galleries/{ids[gone]}").status_code
        r = httpx.post(
            f"{urls[1]}/v1/recognize",
            files=[views[0][2].part("probe")],
            data={"model": views[0][2].model, "pose": views[0][2].pose_json, "top_k": "50"},
            timeout=600,
        )
        names = [m["gallery_name"] for m in r.json().get("matches", [])]
        b_get = httpx.get(f"{urls[1]}/v1/galleries/{ids[gone]}").status_code
    finally:
        stop_all([*procs, redis_proc])

    print(
        f"\n{args.requests} concurrent POST /v1/recognize on 2 API processes + 2 workers "
        f"({args.galleries} galleries, {3 * args.galleries} images enrolled)"
    )
    print(f"answers by status: {dict(sorted(codes.items()))}; 5xx: {sum(n for c, n in codes.items() if c >= 500)}")
    print(
        f"latency p50 {statistics.median(lat):.2f} s, p95 {p95:.2f} s, max {lat[-1]:.2f} s; "
        f"wall {wall:.1f} s = {args.requests / wall:.2f} recognitions/s"
    )
    print(f"right gallery first: {right} of {args.requests}")
    total = sum(per_image.values())
    print(
        "stored per enrolled image: "
        + ", ".join(f"{k} {v / 1e3:.0f} kB" for k, v in per_image.items())
        + f"; total {total / 1e3:.0f} kB = {1e9 / total:.0f} images per GB of database"
    )
    print(
        f"deleted {gone} through A ({deleted}); B: GET {b_get}, recognize lists it: {gone in names} "
        f"(answer {r.status_code}, {len(names)} galleries)"
    )


if __name__ == "__main__":
    run(main)
