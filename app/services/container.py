"""The service objects one app instance shares (built at start, closed at shutdown)."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass, field

from sqlalchemy import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.core.config import Settings, configure_engine
from app.db.migrate import upgrade_to_head
from app.db.session import make_engine, make_session_factory
from app.services.calibrations import CalibrationStore
from app.services.fit_cache import FitCache
from app.services.fit_gate import FitGate
from app.services.jobs import JobRunner, ThreadJobRunner, fail_interrupted_jobs
from app.services.previews import PreviewStore
from app.services.progress import ProgressStore
from engine.core.errors import VmatchError

log = logging.getLogger("vmatch.services")


def make_runner(settings: Settings) -> JobRunner:
    """The runner the settings name: the embedded thread pool, or the Celery queue (imported
    only then, so the embedded default needs no broker and no celery package)."""
    if settings.job_backend == "celery":
        try:
            from app.services.queue import CeleryJobRunner
        except ModuleNotFoundError as exc:
            raise VmatchError(f"VMATCH_JOB_BACKEND=celery needs {exc.name}: pip install 'vmatch[queue]'") from None
        return CeleryJobRunner(settings)
    return ThreadJobRunner(settings.job_workers)


@dataclass
class Services:
    settings: Settings
    engine: Engine
    sessions: sessionmaker[Session]
    previews: PreviewStore
    fit_cache: FitCache
    runner: JobRunner
    interrupted_jobs: int = 0
    calibrations: CalibrationStore | None = None
    extras: dict = field(default_factory=dict)
    fit_gate: FitGate = field(default_factory=lambda: FitGate(2, 8))
    progress: ProgressStore = field(default_factory=ProgressStore)  # app.services.progress

    @classmethod
    def start(cls, settings: Settings, runner: JobRunner | None = None) -> Services:
        """Open the database, apply migrations, fail jobs a previous process left unfinished
        (embedded runner only). ``runner`` defaults to the one ``VMATCH_JOB_BACKEND`` names."""
        configure_engine(settings)  # the engine's folders: user templates, pose library cache
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        engine = make_engine(settings.resolved_database_url)
        upgrade_to_head(engine)
        sessions = make_session_factory(engine)
        runner = runner or make_runner(settings)
        # Only the embedded runner's jobs die with a process; queue jobs belong to the workers.
        interrupted = fail_interrupted_jobs(sessions) if runner.backend == "thread" else 0
        services = cls(
            settings=settings,
            engine=engine,
            sessions=sessions,
            previews=PreviewStore(settings.previews_dir, settings.max_previews),
            fit_cache=FitCache(settings.fit_cache_size),
            runner=runner,
            interrupted_jobs=interrupted,
            calibrations=CalibrationStore(sessions, settings),
            fit_gate=FitGate(settings.fit_workers, settings.fit_queue_depth),
        )
        services.calibrations.load()
        if settings.preload_fits and settings.fit_cache_size > 0:
            threading.Thread(target=services.preload_fits, name="vmatch-preload", daemon=True).start()
        return services

    def preload_fits(self) -> int:
        """Fill the fit cache with the newest stored fits (up to its size); returns how many.
        Deserialising costs ~8 ms a fit, so 1,000 fits would make the first recognition after a
        restart take seconds; loading them here, in the background, avoids that."""
        from sqlalchemy import select

        from app.db.models import Image
        from app.services.matching import load_fits

        try:
            with self.sessions() as s:
                ids = s.scalars(
                    select(Image.id).order_by(Image.created_at.desc()).limit(self.settings.fit_cache_size)
                ).all()
            loaded = 0
            for i in range(0, len(ids), 200):
                if self.runner.stopping:
                    break
                self.fit_cache.get_many(list(ids[i : i + 200]), lambda m: load_fits(self, m))
                loaded += len(ids[i : i + 200])
            return loaded
        except Exception:  # a closed database at shutdown, or a bad blob: recognition loads lazily
            log.warning("preloading the fit cache stopped early", exc_info=True)
            return 0

    def close(self) -> None:
        self.runner.shutdown(wait=True)
        self.engine.dispose()
