"""Enrollment throughput (fits per second) through the job queue against the embedded runner,
measured side by side in one run.

    .venv/bin/python -m bench.bench_jobs [--jobs 4] [--images 3] [--rounds 3] [--search]

Setup: a throw-away Redis (Debian's ``redis-server``) and SQLite database in a temporary
folder; two ``vmatch worker`` processes, started before this process makes any GL context:
``w1`` takes queues ``one`` and ``two``, ``w2`` only ``two``, so jobs sent to ``one`` run on
one worker and jobs sent to ``two`` on both. Images are our own renders (engine.sim via
tests.app.conftest.render_shot: five templates, several colours and poses), fitted with their
known model and pose, or with the full pose search (``--search``).

Each round sends ``--jobs`` jobs of ``--images`` images at once through the API
(``POST /v1/galleries/{id}/images``, TestClient) to each mode in turn, and times from the first
request to the last job done: embedded (``job_backend=thread``, the default two job threads in
the API process), queue with 1 worker, queue with 2 workers. One job runs on one worker, so
only several jobs in flight can use several workers. The first round warms every process up
(templates, GL context) and is not counted. Table: medians over ``--rounds``.
"""

from __future__ import annotations

import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from bench.common import COLOURS, MODELS, parser, run, start_redis, start_workers, stop_all


def make_shots(n: int):
    from tests.app.conftest import render_shot

    return [
        render_shot(
            model=MODELS[i % 5],
            azimuth=20.0 + 37.0 * i % 140,
            elevation=8.0 + (i % 3) * 4,
            albedo=COLOURS[(i // 5) % 5],
            seed=i,
        )
        for i in range(n)
    ]


def run_round(client, shots, jobs: int, per_job: int, search: bool, tag: str) -> float:
    """Send ``jobs`` jobs at once; seconds from the first request until all are done."""
    t0 = time.perf_counter()
    ids = []
    for j in range(jobs):
        g = client.post("/v1/galleries", json={"name": f"{tag}-{j}-{time.time_ns()}"}).json()
        part = shots[j * per_job : (j + 1) * per_job]
        if search:
            files, data = [s.part(filename=f"{k}.png") for k, s in enumerate(part)], {}
        else:  # one model + pose applies to every image of a request: send copies of one shot
            files = [part[0].part(filename=f"{k}.png") for k in range(per_job)]
            data = {"model": part[0].model, "pose": part[0].pose_json}
        r = client.post(f"/v1/galleries/{g['id']}/images", files=files, data=data)
        if r.status_code != 202:
            sys.exit(f"bench_jobs: enrolment answered {r.status_code}: {r.text}")
        ids.append(r.json()["job"])
    pending = set(ids)
    while pending:
        for jid in list(pending):
            job = client.get(f"/v1/jobs/{jid}").json()
            if job["state"] == "failed":
                sys.exit(f"bench_jobs: job failed: {job.get('error')}")
            if job["state"] == "done":
                pending.discard(jid)
        time.sleep(0.02)
    return time.perf_counter() - t0


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--jobs", type=int, default=4, help="jobs in flight per round (default 4)")
    ap.add_argument("--images", type=int, default=3, help="images per job (default 3)")
    ap.add_argument("--rounds", type=int, default=3, help="timed rounds per mode (default 3)")
    ap.add_argument("--search", action="store_true", help="fit with the pose search (default: known pose)")
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="vmatch-bench-jobs-"))
    redis_proc, broker = start_redis(tmp)
    db = f"sqlite:///{tmp / 'data' / 'vmatch.db'}"
    env = {
        "VMATCH_JOB_BACKEND": "celery",
        "VMATCH_BROKER_URL": broker,
        "VMATCH_DATABASE_URL": db,
        "VMATCH_DATA_DIR": str(tmp / "data"),
        "VMATCH_JOB_QUEUE": "two",
        "VMATCH_PRELOAD_FITS": "false",
    }
    from app.core.config import Settings
    from app.db.migrate import upgrade_to_head
    from app.db.session import make_engine

    eng = make_engine(db)
    upgrade_to_head(eng)  # before the workers start: they find the schema ready
    eng.dispose()
    workers = start_workers(env, tmp)  # before any GL context exists in this process
    try:
        from fastapi.testclient import TestClient

        from app.main import create_app

        base = {"data_dir": tmp / "data", "database_url": db, "preload_fits": False, "api_key": None}
        modes = {
            "embedded (thread, 2 job threads)": Settings(**base, job_backend="thread", job_workers=2),
            "queue, 1 worker": Settings(**base, job_backend="celery", broker_url=broker, job_queue="one"),
            "queue, 2 workers": Settings(**base, job_backend="celery", broker_url=broker, job_queue="two"),
        }
        per_round = args.jobs * args.images
        shots = make_shots(per_round)
        clients = {name: TestClient(create_app(s), base_url="http://127.0.0.1") for name, s in modes.items()}
        for c in clients.values():
            c.__enter__()
        times: dict[str, list[float]] = {name: [] for name in modes}
        for r in range(args.rounds + 1):  # round 0 warms up
            for name, c in clients.items():
                dt = run_round(c, shots, args.jobs, args.images, args.search, f"r{r}")
                if r > 0:
                    times[name].append(dt)
                print(f"  round {r} {name}: {per_round} fits in {dt:.2f} s", file=sys.stderr)
        for c in clients.values():
            c.__exit__(None, None, None)
    finally:
        stop_all([*workers, redis_proc])
    fit = "pose search" if args.search else "known model and pose"
    print(
        f"\nEnrollment throughput, {args.jobs} jobs x {args.images} images per round ({fit}), "
        f"{os.cpu_count()} CPUs, medians of {args.rounds} rounds"
    )
    base_t = statistics.median(times["embedded (thread, 2 job threads)"])
    print(f"{'runner':34s}  {'s/round':>8s}  {'fits/s':>7s}  {'vs embedded':>11s}")
    for name, ts in times.items():
        m = statistics.median(ts)
        print(f"{name:34s}  {m:8.2f}  {per_round / m:7.2f}  {base_t / m:10.2f}x")
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    run(main)
