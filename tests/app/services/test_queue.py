"""Jobs through the Celery queue with real worker processes (``vmatch worker``) and a real
Redis: marked ``celery``, run when ``VMATCH_TEST_BROKER_URL`` is set (scripts/ci-celery.sh).

The API side is a TestClient with ``job_backend=celery``; workers are separate processes on the
same database, as in a deployment. Leases are short (2 s) so that a killed worker's job is
taken over within seconds."""

from __future__ import annotations

import os
import signal
import time

import pytest
from sqlalchemy import func, select

from tests.app.conftest import known_pose_fields
from tests.app.live import start_worker

BROKER_URL = os.environ.get("VMATCH_TEST_BROKER_URL", "").strip()
if BROKER_URL and os.environ.get("PYTEST_XDIST_WORKER"):  # one Redis database per xdist worker
    BROKER_URL = f"{BROKER_URL.rsplit('/', 1)[0]}/{1 + int(os.environ['PYTEST_XDIST_WORKER'].lstrip('gw'))}"
pytestmark = [
    pytest.mark.celery,
    pytest.mark.skipif(not BROKER_URL, reason="VMATCH_TEST_BROKER_URL is not set (scripts/ci-celery.sh)"),
]
LEASE_S = 2.0


@pytest.fixture
def queue_env(settings_factory, tmp_path):
    """Settings for the API and the workers' environment: one database, one store, one broker."""
    import redis

    redis.Redis.from_url(BROKER_URL).flushdb()  # no message of an earlier test
    s = settings_factory(job_backend="celery", broker_url=BROKER_URL, job_lease_s=LEASE_S, job_max_attempts=3)
    env = {
        "VMATCH_DATABASE_URL": s.resolved_database_url,
        "VMATCH_DATA_DIR": str(s.data_dir),
        "VMATCH_BROKER_URL": BROKER_URL,
        "VMATCH_JOB_LEASE_S": str(LEASE_S),
        "VMATCH_JOB_MAX_ATTEMPTS": "3",
    }
    return s, env


@pytest.fixture
def workers(tmp_path):
    """Start workers with ``workers(env, name)``; all are stopped at teardown (the log of each
    is printed when the test failed)."""
    procs = []

    def start(env, name):
        p = start_worker(env, f"{name}@test", tmp_path / f"{name}.log")
        procs.append(p)
        return p

    yield start
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
    for p in procs:
        try:
            p.wait(timeout=20)
        except Exception:
            p.kill()
    for log in sorted(tmp_path.glob("*.log")):
        print(f"--- {log.name}\n{log.read_text(errors='replace')[-3000:]}")


def _client(client_factory, s):
    return client_factory(
        **{k: getattr(s, k) for k in ("job_backend", "broker_url", "job_lease_s", "job_max_attempts")}
    )


def _wait(client, job_id, until, alive=(), timeout=120.0) -> dict:
    """Poll the job until ``until(job)``; fails at once when a worker of ``alive`` exits."""
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        job = client.get(f"/v1/jobs/{job_id}").json()
        if until(job):
            return job
        dead = [p.args for p in alive if p.poll() is not None]
        assert not dead, f"a worker exited: {dead}"
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} never got there: {job}")


def _enrol(client, name: str, n: int, shot) -> tuple[dict, str]:
    """A gallery and a job of ``n`` copies of ``shot`` named 00.png, 01.png, ...; (gallery, job id)."""
    g = client.post("/v1/galleries", json={"name": name}).json()
    r = client.post(
        f"/v1/galleries/{g['id']}/images",
        files=[shot.part(filename=f"{i:02d}.png") for i in range(n)],
        data=known_pose_fields(shot),
    )
    assert r.status_code == 202, r.text
    return g, r.json()["job"]


def test_a_job_runs_on_a_worker_process(client_factory, queue_env, workers, shot):
    s, env = queue_env
    c = _client(client_factory, s)
    w1 = workers(env, "w1")
    g, job_id = _enrol(c, "queued", 3, shot)
    job = _wait(c, job_id, lambda j: j["state"] in ("done", "failed"), [w1])
    assert job["state"] == "done" and job["done"] == 3 and job["attempts"] == 1, job
    assert [x["filename"] for x in job["result"]["images"]] == ["00.png", "01.png", "02.png"]
    assert c.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 3


def test_an_api_process_starting_leaves_running_queue_jobs_alone(client_factory, queue_env, workers, shot):
    s, env = queue_env
    c = _client(client_factory, s)
    w1 = workers(env, "w1")
    n = 8
    _, job_id = _enrol(c, "kept running", n, shot)
    _wait(c, job_id, lambda j: j["done"] >= 1, [w1])
    c2 = _client(client_factory, s)  # a second API process starts meanwhile
    assert c2.get(f"/v1/jobs/{job_id}").json()["state"] == "running"
    job = _wait(c2, job_id, lambda j: j["state"] in ("done", "failed"), [w1])
    assert job["state"] == "done" and job["done"] == n and job["attempts"] == 1


def test_a_worker_stopped_with_sigterm_hands_its_job_to_another(client_factory, queue_env, workers, shot):
    s, env = queue_env
    env = {**env, "VMATCH_JOB_MAX_ATTEMPTS": "1"}  # a graceful hand-back is no failed attempt
    c = _client(client_factory, s.model_copy(update={"job_max_attempts": 1}))
    first = workers(env, "first")
    n = 10
    g, job_id = _enrol(c, "handed over", n, shot)
    _wait(c, job_id, lambda j: j["done"] >= 1, [first])
    first.send_signal(signal.SIGTERM)
    assert first.wait(timeout=60) == 0  # it stopped after the image in hand
    job = c.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "queued" and 1 <= job["done"] < n, job
    second = workers(env, "second")
    job = _wait(c, job_id, lambda j: j["state"] in ("done", "failed"), [second])
    assert job["state"] == "done" and job["done"] == n and job["attempts"] == 1, job
    assert c.get(f"/v1/galleries/{g['id']}").json()["image_count"] == n


@pytest.mark.parametrize("max_attempts", [3, 1])
def test_kill_9_of_a_worker_mid_enrolment(client_factory, queue_env, workers, shot, max_attempts):
    """Nothing half-written; the job is taken over by another worker and finished (attempt 2),
    or, allowed one attempt only, ends failed with the reason."""
    from app.db.models import Image, Job, JobInput
    from app.db.session import make_engine, make_session_factory

    s, env = queue_env
    env = {**env, "VMATCH_JOB_MAX_ATTEMPTS": str(max_attempts)}
    s = s.model_copy(update={"job_max_attempts": max_attempts})
    c = _client(client_factory, s)
    victim = workers(env, "victim")
    n = 10
    g, job_id = _enrol(c, "interrupted", n, shot)
    _wait(c, job_id, lambda j: j["done"] >= 2, [victim])
    victim.send_signal(signal.SIGKILL)
    victim.wait(timeout=10)

    engine = make_engine(s.resolved_database_url)
    sessions = make_session_factory(engine)
    with sessions() as db:  # before anyone takes over: every row whole, progress = rows committed
        job = db.get(Job, job_id)
        rows = db.execute(
            select(func.length(Image.fit_blob), func.length(Image.original), Image.job_position).where(
                Image.gallery_id == g["id"]
            )
        ).all()
        staged = db.scalar(select(func.count()).select_from(JobInput).where(JobInput.job_id == job_id))
        assert job.state == "running" and job.attempts == 1
        assert len(rows) == job.done and staged == n - job.done
        assert all(b > 1000 and o == len(shot.png) for b, o, _ in rows)
        assert sorted(p for _, _, p in rows) == list(range(job.done))
        done_at_kill = job.done

    rescuer = workers(env, "rescuer")
    job = _wait(c, job_id, lambda j: j["state"] in ("done", "failed"), [rescuer])
    with sessions() as db:
        positions = sorted(db.scalars(select(Image.job_position).where(Image.gallery_id == g["id"])).all())
    engine.dispose()
    if max_attempts > 1:
        assert job["state"] == "done" and job["attempts"] == 2 and job["done"] == n, job
        assert positions == list(range(n))  # every input once: none lost, none enrolled twice
        assert [x["filename"] for x in job["result"]["images"]] == [f"{i:02d}.png" for i in range(n)]
    else:
        assert job["state"] == "failed" and job["attempts"] == 1, job
        assert job["error"].startswith("The job's worker stopped before it finished, 1 time(s), the most allowed")
        assert f"{done_at_kill} of {n} images were processed" in job["error"]
        assert positions == list(range(done_at_kill))
        assert len(job["result"]["images"]) == done_at_kill
