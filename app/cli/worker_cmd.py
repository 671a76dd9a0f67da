"""``vmatch worker [--data-dir DIR] [--name NAME] [--also-queues Q1,Q2]``: a queue worker for enrollment jobs.

Needs ``VMATCH_JOB_BACKEND=celery`` and ``VMATCH_BROKER_URL`` (Redis), and the same
``VMATCH_DATABASE_URL`` and ``VMATCH_STORE_DIR`` as the API processes. One process runs one
job at a time (Celery's solo pool: its GL context is made in this process, after start, and
nothing forks); run one worker per core. SIGTERM gives the job in hand back between two
images; ``kill -9`` is survived too (app.services.queue).
"""

from __future__ import annotations

import os
import re


def register(sub) -> None:
    from app.core.config import cap_decoder_pixels

    cap_decoder_pixels()
    p = sub.add_parser("worker", help="run a queue worker for enrollment jobs (VMATCH_JOB_BACKEND=celery)")
    p.add_argument("--data-dir", default=None, help="folder for the database and previews (VMATCH_DATA_DIR)")
    p.add_argument("--name", default=None, help="Celery node name (default celery@<host>); unique per worker")
    p.add_argument(
        "--also-queues",
        default="",
        metavar="Q1,Q2",
        help="more queues to take jobs from, besides VMATCH_JOB_QUEUE (comma-separated)",
    )
    p.add_argument("--log-level", default="info", choices=("critical", "error", "warning", "info", "debug"))
    p.set_defaults(func=run)


def run(args) -> None:
    from app.cli import CliError

    if args.data_dir:
        os.environ["VMATCH_DATA_DIR"] = args.data_dir
    from pydantic import ValidationError

    from app.core.config import Settings

    try:
        settings = Settings()
    except ValidationError as exc:
        raise CliError(f"vmatch worker: bad setting: {exc.errors()[0]['loc'][0]}: {exc.errors()[0]['msg']}") from None
    if settings.job_backend != "celery":
        raise CliError("vmatch worker: set VMATCH_JOB_BACKEND=celery (and VMATCH_BROKER_URL) to run queue workers")
    try:
        from app.services.worker import run_worker
    except ModuleNotFoundError as exc:
        raise CliError(f"vmatch worker: {exc.name} is not installed; pip install 'vmatch[queue]'") from None
    extra = tuple(q.strip() for q in args.also_queues.split(",") if q.strip())
    bad = [q for q in extra if not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", q)]
    if bad:
        raise CliError(f"vmatch worker: bad queue name {bad[0]!r} (letters, digits, _ . - only)")
    run_worker(settings, loglevel=args.log_level, hostname=args.name, extra_queues=extra)
    return None
