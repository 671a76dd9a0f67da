"""Distributed jobs on Celery 5 with Redis as broker (``VMATCH_JOB_BACKEND=celery``).

The broker carries only ``(function name, job id)``; inputs, progress and results stay in the
database (``job_inputs``, ``jobs``), so any worker that reaches the database can run any job,
and the API answers ``GET /v1/jobs/{id}`` from the database alone (no result backend).

Delivery: late acknowledgement (``task_acks_late``; a message is acknowledged when the task
returns, and one whose worker died is delivered again after ``VMATCH_JOB_VISIBILITY_S``), one
message prefetched per worker, and a lease in the database (app.services.leases) that decides
who runs a job, so a duplicate delivery is a no-op. A worker killed mid-job stops renewing its
lease; within ``VMATCH_JOB_LEASE_S`` plus one reaper tick another worker's ``Reaper`` sends the
job again, a worker claims it (attempt 2) and skips the inputs already committed; after
``VMATCH_JOB_MAX_ATTEMPTS`` claims the job ends failed with the reason.

Processes and OpenGL: ``vmatch worker`` runs Celery's ``solo`` pool, one job at a time in the
worker's own process. The engine creates its GL context lazily, on its own GL thread, at the
first fit in that process; nothing forks after that (solo never forks), so no context is ever
inherited through a fork. Scale by running more worker processes (``docker compose up --scale
worker=N``), one per core: a fit keeps about one core busy.
"""

from __future__ import annotations

import importlib
import logging
import os
import socket
import threading
from collections.abc import Callable
from datetime import timedelta
from typing import Any

from celery import Celery
from sqlalchemy import update

from app.db.models import Job, utcnow
from app.services.leases import expired_jobs

log = logging.getLogger("vmatch.queue")

TASK = "vmatch.run_job"
# The job functions a message may name (nothing else is imported from a message).
JOB_FUNCTIONS = {"app.services.enrollment:run_enrollment_job"}

_worker_services = None  # the Services of this worker process (``bind_services``)


def function_name(fn: Callable) -> str:
    return f"{fn.__module__}:{fn.__qualname__}"


def resolve(name: str) -> Callable:
    if name not in JOB_FUNCTIONS:
        raise ValueError(f"no job function {name!r}")
    module, attr = name.split(":")
    return getattr(importlib.import_module(module), attr)


def make_celery(settings) -> Celery:
    """The Celery app of ``settings`` (broker ``VMATCH_BROKER_URL``), with the one task."""
    app = Celery("vmatch", broker=settings.broker_url, set_as_current=False)
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1,
        task_ignore_result=True,
        task_default_queue=settings.job_queue,
        task_serializer="json",
        accept_content=["json"],
        broker_transport_options={"visibility_timeout": settings.job_visibility_s},
        broker_connection_retry_on_startup=True,
        worker_hijack_root_logger=False,
        worker_cancel_long_running_tasks_on_connection_loss=False,
    )
    app.task(name=TASK, ignore_result=True)(_run_job)
    return app


def _run_job(name: str, job_id: str) -> None:
    if _worker_services is None:
        raise RuntimeError("vmatch job messages run only in `vmatch worker` processes")
    resolve(name)(_worker_services, job_id)


class CeleryJobRunner:
    """Sends jobs to the queue. In an API process it runs nothing (``stopping`` only tells
    ``Services`` it is closing); in a worker it is also the identity jobs are claimed with."""

    backend = "celery"

    def __init__(self, settings, celery: Celery | None = None, role: str = "api") -> None:
        self.celery = celery or make_celery(settings)
        self.worker_id = f"{role}:{socket.gethostname()}:{os.getpid()}"
        self.queue = settings.job_queue
        self.lease_s = settings.job_lease_s
        self.max_attempts = settings.job_max_attempts
        self._stop = threading.Event()

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    def submit(self, fn: Callable[..., Any], *args: Any) -> None:
        """``submit(run_enrollment_job, services, job_id)``: send the job id. A broker that is
        away is logged; the job stays queued and a worker's reaper sends it again later."""
        _services, job_id = args
        try:
            self.celery.send_task(
                TASK,
                args=[function_name(fn), job_id],
                queue=self.queue,
                retry=True,
                retry_policy={"max_retries": 2, "interval_start": 0.2},
            )
        except Exception:
            log.exception("could not send job %s to the queue; a worker will send it again", job_id)

    def shutdown(self, wait: bool = True) -> None:
        """Tell a worker's job to stop between two images (it is given back); ``Services.close``
        calls it with ``wait`` and then the broker connections are closed too."""
        self._stop.set()
        if wait:
            self.celery.close()


class Reaper:
    """A worker's thread that re-sends jobs nobody runs: a running job whose lease expired (its
    worker died) or a queued job unchanged for ``VMATCH_JOB_REQUEUE_S``; a job claimed
    ``max_attempts`` times ends failed instead. Every worker runs one; a conditional update
    makes one of them win each re-send, at most once per lease period per job."""

    def __init__(self, services, interval_s: float | None = None) -> None:
        self.services = services
        self.interval_s = interval_s or max(1.0, services.runner.lease_s / 2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="vmatch-reaper", daemon=True)

    def start(self) -> Reaper:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while True:
            try:
                self.tick()
            except Exception:  # database or broker briefly away: the next tick tries again
                log.warning("reaper tick failed", exc_info=True)
            if self._stop.wait(self.interval_s):
                return

    def tick(self) -> int:
        """One pass; returns how many jobs were sent again or ended."""
        from app.services.enrollment import fail_exhausted, run_enrollment_job

        svc, runner = self.services, self.services.runner
        with svc.sessions() as s:
            jobs = [
                (j.id, j.state, j.attempts, j.updated_at)
                for j in expired_jobs(s, runner.backend, svc.settings.job_requeue_s)
            ]
        acted = 0
        quiet = utcnow() - timedelta(seconds=runner.lease_s)
        for job_id, state, attempts, updated_at in jobs:
            if state == "running" and updated_at >= quiet:
                continue  # re-sent (or claimed) less than a lease ago
            if state == "running" and attempts >= runner.max_attempts:
                fail_exhausted(svc, job_id)
                acted += 1
                continue
            with svc.sessions.begin() as s:  # only one reaper wins this job's re-send
                won = (
                    s.execute(
                        update(Job)
                        .where(Job.id == job_id, Job.updated_at == updated_at)
                        .values(updated_at=utcnow())
                        .execution_options(synchronize_session=False)
                    ).rowcount
                    == 1
                )
            if won:
                log.warning("job %s (%s, %d attempts) is not being run: sending it again", job_id, state, attempts)
                runner.submit(run_enrollment_job, svc, job_id)
                acted += 1
        return acted


def bind_services(services) -> None:
    """The Services this worker process runs its jobs with (app.services.worker; None unbinds)."""
    global _worker_services
    _worker_services = services
