"""Jobs: long work with progress, recorded in the ``jobs`` table, run by a ``JobRunner``.

The runner is one small interface (``submit(fn, *args)``, ``shutdown()``, ``stopping``):
the embedded default runs jobs in-process on a thread pool; a distributed queue can take its
place, since a job's inputs live in the database (``job_inputs``) and the function needs
only the job id. Two runners exist:

- ``ThreadJobRunner`` (``VMATCH_JOB_BACKEND=thread``, the default): jobs run in the server
  process, and a job of that backend still queued or running when the process dies is marked
  failed with a reason at the next start (``fail_interrupted_jobs``), never left running. One
  server process per database with this backend.
- ``app.services.queue.CeleryJobRunner`` (``celery``): the server only sends the job id to a
  Celery queue; ``vmatch worker`` processes run it under a lease (app.services.leases). A
  server starting leaves those jobs alone: workers re-send jobs whose lease expired.

A runner says who it is (``backend``, ``worker_id``) and how it holds jobs (``lease_s``: None
for a lease that never expires; ``max_attempts``: claims before a job ends failed).
"""

from __future__ import annotations

import logging
import os
import socket
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any, Protocol

from sqlalchemy import delete, select
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Image, Job, JobInput, utcnow
from engine.core.errors import NotFoundError

log = logging.getLogger("vmatch.jobs")

ACTIVE_STATES = ("queued", "running")


class JobRunner(Protocol):
    """Where jobs run. ``fn(*args)`` must record its own progress and outcome in the database."""

    backend: str
    worker_id: str
    lease_s: float | None
    max_attempts: int

    @property
    def stopping(self) -> bool: ...

    def submit(self, fn: Callable[..., Any], *args: Any) -> None: ...

    def shutdown(self, wait: bool = True) -> None: ...


class ThreadJobRunner:
    """The embedded runner: a thread pool in the server process.

    ``shutdown`` sets ``stopping`` (jobs check it between images and end as failed with a
    reason) and drops jobs not yet started (they read failed at the next start).
    """

    backend = "thread"
    lease_s = None  # the process is the owner: its jobs end with it (fail_interrupted_jobs)
    max_attempts = 1

    def __init__(self, workers: int = 2) -> None:
        self.worker_id = f"thread:{socket.gethostname()}:{os.getpid()}"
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
    out = {
        "id": job.id,
        "kind": job.kind,
        "state": job.state,
        "done": job.done,
        "total": job.total,
        "gallery_id": job.gallery_id,
        "attempts": job.attempts,
        "created_at": job.created_at,
        "updated_at": job.updated_at,
    }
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
    """Mark every queued/running job of the embedded runner failed (called once at start of a
    thread-backend server, before jobs run). Queue jobs are left to the workers."""
    with session_factory.begin() as s:
        jobs = s.scalars(select(Job).where(Job.state.in_(ACTIVE_STATES), Job.backend == "thread")).all()
        for job in jobs:
            # what the job had done when it was cut off: the images it enrolled (in input order),
            # the per-image errors it kept, and the inputs it never got to
            rows = s.execute(
                select(Image.id, Image.filename, Image.job_position)
                .where(Image.job_id == job.id)
                .order_by(Image.job_position)
            ).all()
            left = s.scalars(
                select(JobInput.position).where(JobInput.job_id == job.id).order_by(JobInput.position)
            ).all()
            job.result = {
                "images": [{"id": i, "filename": f, "index": k} for i, f, k in rows],
                "errors": list((job.result or {}).get("errors", [])),
                "not_processed": list(left),
            }
            job.state = "failed"
            job.error = (
                f"The server stopped before this job finished: {len(rows)} of {job.total} images were "
                f"enrolled ({job.done} processed); send the {len(left)} not processed (result."
                f"not_processed) again."
            )
            job.updated_at = utcnow()
        if jobs:
            s.execute(delete(JobInput).where(JobInput.job_id.in_([j.id for j in jobs])))
    return len(jobs)
