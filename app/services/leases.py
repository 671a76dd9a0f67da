"""Who runs a job: claims, leases and heartbeats in the ``jobs`` table, so that several worker
processes (and machines) can share jobs through a queue without running one twice.

Conventions: a job is *claimed* with one conditional UPDATE (``queued``, or ``running`` with an
expired lease, and fewer than ``max_attempts`` claims so far): it becomes ``running`` with
``worker`` = the claimant and ``lease_until`` = now + ``lease_s``, and ``attempts`` goes up by
one. The owner renews the lease (``renew``, every lease/3 seconds) and makes every commit
conditional on still owning it (``hold``, the transaction's first statement), so a worker that lost its lease
(paused past it,
another took over) stops without writing. A lease of ``None`` (the embedded thread runner)
never expires: such jobs are the server process's own (see ``jobs.fail_interrupted_jobs``).
Times are UTC datetimes from the claimant's clock; machines need synchronised clocks (NTP),
with an error well under the lease (30 s by default).

Worked example: lease 30 s, worker A claims at 12:00:00 (lease to 12:00:30), renews at :10
and :20, is killed at :25; at 12:00:50 the lease has expired, a reaper re-sends the job, B
claims it (attempt 2) and skips the inputs A committed. A worker stopped gracefully
(SIGTERM) ``release``s its job between two images instead: queued again, the attempt not
counted, and sent again at once.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy import and_, or_, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, utcnow

log = logging.getLogger("vmatch.leases")


@dataclass(frozen=True)
class Claim:
    """The outcome of ``claim``: ``claimed`` (run it), ``busy`` (a live owner has it), ``ended``
    (done, failed or gone) or ``exhausted`` (claimed ``max_attempts`` times already)."""

    status: str
    attempt: int = 0


def _claimable(now, max_attempts: int):
    expired = and_(Job.state == "running", Job.lease_until.is_not(None), Job.lease_until < now)
    return and_(or_(Job.state == "queued", expired), Job.attempts < max_attempts)


def claim(sessions: sessionmaker[Session], job_id: str, worker: str, lease_s: float | None, max_attempts: int) -> Claim:
    """Take ``job_id`` for ``worker`` if nobody live holds it (one atomic UPDATE)."""
    now = utcnow()
    until = None if lease_s is None else now + timedelta(seconds=lease_s)
    with sessions.begin() as s:
        n = s.execute(
            update(Job)
            .where(Job.id == job_id, _claimable(now, max_attempts))
            .values(state="running", worker=worker[:200], lease_until=until, attempts=Job.attempts + 1, updated_at=now)
            .execution_options(synchronize_session=False)
        ).rowcount
        job = s.get(Job, job_id, populate_existing=True)
        if job is None or job.state in ("done", "failed"):
            return Claim("ended")
        if n == 1:
            return Claim("claimed", job.attempts)
        live = job.state == "running" and (job.lease_until is None or job.lease_until >= now)
        return Claim("busy" if live else "exhausted", job.attempts)


def renew(sessions: sessionmaker[Session], job_id: str, worker: str, lease_s: float) -> bool:
    """Push the lease forward; False when ``worker`` no longer owns the running job."""
    with sessions.begin() as s:
        n = s.execute(
            update(Job)
            .where(Job.id == job_id, Job.worker == worker[:200], Job.state == "running")
            .values(lease_until=utcnow() + timedelta(seconds=lease_s))
            .execution_options(synchronize_session=False)
        ).rowcount
    return n == 1


def release(sessions: sessionmaker[Session], job_id: str, worker: str) -> bool:
    """Give a running job back (a worker that is stopping): it is ``queued`` again, claimable
    at once, and the claim it had is not counted (a graceful stop is no failed attempt).
    False when ``worker`` did not own it (nothing changed)."""
    with sessions.begin() as s:
        n = s.execute(
            update(Job)
            .where(Job.id == job_id, Job.worker == worker[:200], Job.state == "running")
            .values(state="queued", worker=None, lease_until=None, attempts=Job.attempts - 1, updated_at=utcnow())
            .execution_options(synchronize_session=False)
        ).rowcount
    return n == 1


def owns(job: Job | None, worker: str) -> bool:
    """May ``worker`` still write for this job (as read; ``hold`` makes it hold until commit)?"""
    return job is not None and job.state == "running" and job.worker == worker[:200]


def hold(session: Session, job_id: str, worker: str) -> bool:
    """The first statement of a transaction that writes for a job: True when ``worker`` owns
    the running job, and then it keeps owning it until the commit. It is an UPDATE of the job's
    row, so it takes the row's write lock (PostgreSQL) or the database's (SQLite) before any
    read: a claim by another worker waits for this commit, or has already made the UPDATE
    match nothing. A plain read (``owns``) would let a claim land between check and write."""
    n = session.execute(
        update(Job)
        .where(Job.id == job_id, Job.worker == worker[:200], Job.state == "running")
        .values(updated_at=utcnow())
        .execution_options(synchronize_session=False)
    ).rowcount
    return n == 1


def expired_jobs(session: Session, backend: str, idle_s: float) -> list[Job]:
    """Jobs of ``backend`` nobody is running: ``running`` with a lease expired, or ``queued``
    with no change for ``idle_s`` seconds (a message the broker lost)."""
    now = utcnow()
    quiet = now - timedelta(seconds=idle_s)
    q = select(Job).where(
        Job.backend == backend,
        or_(
            and_(Job.state == "running", Job.lease_until.is_not(None), Job.lease_until < now),
            and_(Job.state == "queued", Job.updated_at < quiet),
        ),
    )
    return list(session.scalars(q).all())


class Heartbeat:
    """Renews a claimed job's lease on a thread until stopped; ``lost`` is set when it could
    not (another worker owns the job now), and the job must stop without writing."""

    def __init__(self, sessions: sessionmaker[Session], job_id: str, worker: str, lease_s: float) -> None:
        self._args = (sessions, job_id, worker, lease_s)
        self._stop = threading.Event()
        self.lost = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=f"vmatch-lease-{job_id[:8]}", daemon=True)

    def __enter__(self) -> Heartbeat:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        lease_s = self._args[3]
        while not self._stop.wait(lease_s / 3):
            try:
                if not renew(*self._args):
                    self.lost.set()
                    return
            except Exception:  # the database is briefly away: try again; the lease covers two misses
                log.warning("renewing the lease of job %s failed", self._args[1], exc_info=True)
