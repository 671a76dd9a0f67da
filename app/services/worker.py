"""One ``vmatch worker`` process: the service objects, the Celery worker and its reaper.

Kept apart from app.services.queue (the runner and the task the API also uses) so that the
container, which picks the runner, and the worker, which builds a container, import one way.
"""

from __future__ import annotations

from app.services.container import Services
from app.services.queue import CeleryJobRunner, Reaper, bind_services, make_celery


def run_worker(
    settings, loglevel: str = "info", hostname: str | None = None, extra_queues: tuple[str, ...] = ()
) -> None:
    """Run one worker process until it is stopped (SIGTERM/SIGINT: the job in hand is given
    back between two images, and another worker goes on with it). It consumes
    ``VMATCH_JOB_QUEUE`` and ``extra_queues``; its reaper re-sends to ``VMATCH_JOB_QUEUE``."""
    from celery.signals import worker_shutting_down

    celery = make_celery(settings)
    runner = CeleryJobRunner(settings, celery, role="worker")
    # Workers never recognise: no fit cache, no preloading. Services opens the database here, in the
    # process that runs the jobs (solo pool: nothing forks later).
    services = Services.start(settings.model_copy(update={"preload_fits": False, "fit_cache_size": 0}), runner=runner)
    bind_services(services)
    worker_shutting_down.connect(lambda **_: runner.shutdown(wait=False), weak=False)
    reaper = Reaper(services).start()
    argv = [
        "worker",
        "--pool=solo",
        "--concurrency=1",
        f"--loglevel={loglevel}",
        "-Q",
        ",".join(dict.fromkeys((settings.job_queue, *extra_queues))),
        "--without-gossip",
        "--without-mingle",
    ]
    if hostname:
        argv += ["-n", hostname]
    try:
        celery.worker_main(argv)
    finally:
        reaper.stop()
        services.close()
        bind_services(None)
