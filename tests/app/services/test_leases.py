"""Job claims and leases: one owner at a time, an expired lease can be taken over, attempts are
bounded, and a finished job is never claimed again (no fitting here: rows only)."""

from __future__ import annotations

import time
from datetime import timedelta

import pytest

from app.db.migrate import upgrade_to_head
from app.db.models import Job, utcnow
from app.db.session import make_engine, make_session_factory
from app.services.leases import Heartbeat, claim, hold, owns, release, renew


@pytest.fixture
def sessions(database_url):
    engine = make_engine(database_url)
    upgrade_to_head(engine)
    yield make_session_factory(engine)
    engine.dispose()


def _job(sessions, **values) -> str:
    with sessions.begin() as s:
        job = Job(kind="enroll", total=3, backend="celery", **values)
        s.add(job)
        s.flush()
        return job.id


def _get(sessions, job_id) -> Job:
    with sessions() as s:
        return s.get(Job, job_id)


@pytest.mark.slow
def test_first_claim_wins_and_a_second_is_busy(sessions):
    jid = _job(sessions)
    assert claim(sessions, jid, "worker:a", 30, 3).status == "claimed"
    assert claim(sessions, jid, "worker:b", 30, 3).status == "busy"
    job = _get(sessions, jid)
    assert job.state == "running" and job.worker == "worker:a" and job.attempts == 1
    assert owns(job, "worker:a") and not owns(job, "worker:b")


def test_an_expired_lease_is_taken_over_and_the_old_owner_loses_it(sessions):
    jid = _job(sessions, state="running", worker="worker:dead", attempts=1, lease_until=utcnow() - timedelta(seconds=1))
    c = claim(sessions, jid, "worker:b", 30, 3)
    assert (c.status, c.attempt) == ("claimed", 2)
    assert not renew(sessions, jid, "worker:dead", 30)  # a paused owner finds out and stops
    assert renew(sessions, jid, "worker:b", 30)


def test_a_job_claimed_max_attempts_times_is_exhausted(sessions):
    jid = _job(sessions, state="running", worker="worker:dead", attempts=3, lease_until=utcnow() - timedelta(seconds=1))
    assert claim(sessions, jid, "worker:b", 30, 3).status == "exhausted"
    assert _get(sessions, jid).worker == "worker:dead"  # nothing was changed


@pytest.mark.slow
def test_finished_and_missing_jobs_are_not_claimed(sessions):
    jid = _job(sessions, state="done")
    assert claim(sessions, jid, "worker:a", 30, 3).status == "ended"
    assert claim(sessions, "f" * 32, "worker:a", 30, 3).status == "ended"


def test_a_lease_that_never_expires_is_never_taken_over(sessions):
    jid = _job(sessions)
    assert claim(sessions, jid, "thread:x", None, 1).status == "claimed"
    assert _get(sessions, jid).lease_until is None
    assert claim(sessions, jid, "worker:b", 30, 3).status == "busy"


def test_release_hands_the_job_back_at_once_without_counting_the_attempt(sessions):
    jid = _job(sessions)
    claim(sessions, jid, "worker:a", 30, 1)
    assert not release(sessions, jid, "worker:b")  # not its job: nothing changes
    assert release(sessions, jid, "worker:a")
    assert _get(sessions, jid).state == "queued"
    c = claim(sessions, jid, "worker:b", 30, 1)  # even with one attempt allowed
    assert (c.status, c.attempt) == ("claimed", 1)


@pytest.mark.slow
def test_heartbeat_keeps_the_lease_alive_and_notices_a_takeover(sessions):
    jid = _job(sessions)
    claim(sessions, jid, "worker:a", 1.5, 3)
    with Heartbeat(sessions, jid, "worker:a", 1.5) as beat:
        time.sleep(2.2)  # past the first lease: renewed, so nobody may take it
        assert claim(sessions, jid, "worker:b", 1.5, 3).status == "busy"
        with sessions.begin() as s:  # someone takes the job over
            s.get(Job, jid).worker = "worker:c"
        assert beat.lost.wait(3)


def test_hold_is_true_only_for_the_owner_of_a_running_job(sessions):
    jid = _job(sessions)
    assert claim(sessions, jid, "worker:a", 30, 3).status == "claimed"
    with sessions.begin() as s:
        assert hold(s, jid, "worker:a")
    with sessions.begin() as s:
        assert not hold(s, jid, "worker:b")
    with sessions.begin() as s:  # ended jobs are held by nobody
        s.get(Job, jid).state = "done"
    with sessions.begin() as s:
        assert not hold(s, jid, "worker:a")


def test_a_runner_that_lost_its_job_neither_writes_nor_fails_it(sessions, monkeypatch):
    """Worker A's lease ran out and B took the job over: A's crash handler and A's finish must
    leave B's job running with its inputs (they once failed it and deleted B's inputs)."""
    from types import SimpleNamespace

    from app.db.models import JobInput
    from app.services import enrollment

    jid = _job(sessions, state="running", worker="worker:b", attempts=2, lease_until=utcnow() + timedelta(seconds=30))
    with sessions.begin() as s:
        s.add(JobInput(job_id=jid, position=0, filename="x.png", data=b"x", options={}))
    runner = SimpleNamespace(worker_id="worker:a", lease_s=30.0, max_attempts=3, stopping=False)
    services = SimpleNamespace(sessions=sessions, runner=runner)

    def boom(services, job_id):
        raise RuntimeError("a bug in worker A")

    monkeypatch.setattr(enrollment, "_run", boom)
    enrollment.run_enrollment_job(services, jid)
    enrollment._finish(services, jid, "failed", "A thinks it is done")
    job = _get(sessions, jid)
    assert (job.state, job.worker, job.error) == ("running", "worker:b", None)
    with sessions() as s:
        assert s.get(JobInput, (jid, 0)) is not None


def test_the_owner_crashing_ends_its_job_failed_with_a_reason(sessions, monkeypatch):
    from types import SimpleNamespace

    from app.services import enrollment

    jid = _job(sessions)
    assert claim(sessions, jid, "worker:a", 30, 3).status == "claimed"
    services = SimpleNamespace(sessions=sessions, runner=SimpleNamespace(worker_id="worker:a", lease_s=30.0))

    def boom(services, job_id):
        raise RuntimeError("a bug")

    monkeypatch.setattr(enrollment, "_run", boom)
    enrollment.run_enrollment_job(services, jid)
    job = _get(sessions, jid)
    assert job.state == "failed" and "internal error (RuntimeError)" in job.error
