"""Jobs: long work with progress, recorded in the ``jobs`` table, run by a ``JobRunner``.

The runner is one small interface (``submit(fn, *args)``, ``shutdown()``, ``stopping``):
the embedded default runs jobs in-process on a thread pool; a distributed queue can take its
place, since a job's inputs live in the database (``job_inputs``) and the function needs
only the job id. A job still queued or running when its server process dies is marked
failed with a reason at the next start (``fail_interrupted_jobs``), never left running.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Callable, Protocol

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Job, JobInput, utcnow
from engine.core.errors import NotFoundError

log = logging.getLogger("vmatch.jobs")

ACTIVE_STATES = ("queued", "running")


class JobRunner(Protocol):
    """Where jobs run. ``fn(*args)`` must record its own progress and outcome in the database."""

    @property
    def stopping(self) -> bool: ...

    def submit(self, fn: Callable[..., Any], *args: Any) -> None: ...

    def shutdown(self, wait: bool = True) -> None: ...


class ThreadJobRunner:
    """The embedded runner: a thread pool in the server process.

    ``shutdown`` sets ``stopping`` (jobs check it between images and end as failed with a
    reason) and drops jobs not yet started (they read failed at the next start).
    """

    def __init__(self, workers: int = 2) -> None:
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="vmatch-job")
        self._stop = threading.Event()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        fut = self._pool.submit(fn, *args)
        fut.add_done_callback(_log_failure)

    def shutdown(self, wait: bool = True) -> None:
        self._stop.set()
        self._pool.shutdown(wait=wait, cancel_futures=True)


def _log_failure(fut: Future) -> None:
    if not fut.cancelled() and fut.exception() is not None:
        log.error("job function raised", exc_info=fut.exception())


def job_record(job: Job) -> dict:
    out = {"id": job.id, "kind": job.kind, "state": job.state, "done": job.done, "total": job.total,
           "gallery_id": job.gallery_id, "created_at": job.created_at, "updated_at": job.updated_at}
    if job.result is not None:
        out["result"] = job.result
    if job.error is not None:
        out["error"] = job.error
    return out


def get_job(session: Session, job_id: str) -> Job:
    job = session.get(Job, job_id)
    if job is None:
        raise NotFoundError(f"job {job_id!r} does not exist")
    return job


def fail_interrupted_jobs(session_factory: sessionmaker[Session]) -> int:
    """Mark every queued/running job failed (called once at start, before jobs run)."""
    with session_factory.begin() as s:
        jobs = s.scalars(select(Job).where(Job.state.in_(ACTIVE_STATES))).all()
        for job in jobs:
            job.state = "failed"
            job.error = (f"The server stopped before this job finished ({job.done} of {job.total} "
                         f"images were enrolled); send the remaining images again.")
            job.updated_at = utcnow()
        if jobs:
            s.execute(delete(JobInput).where(JobInput.job_id.in_([j.id for j in jobs])))
    return len(jobs)


def set_state(session_factory: sessionmaker[Session], job_id: str, **values: Any) -> None:
    with session_factory.begin() as s:
        s.execute(update(Job).where(Job.id == job_id).values(updated_at=utcnow(), **values))
