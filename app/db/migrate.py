"""Apply the Alembic migrations in ``migrations/`` (never ``create_all``) when the service starts."""

from __future__ import annotations

import fcntl
from contextlib import contextmanager, nullcontext
from pathlib import Path

from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, text

MIGRATION_LOCK_KEY = 0x766D6174  # "vmat": the advisory lock migrating processes share
MIGRATIONS_DIR = Path(__file__).resolve().parents[2] / "migrations"


def alembic_config(engine: Engine | None = None) -> Config:
    """An Alembic config pointing at the project's migrations (no alembic.ini needed)."""
    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["configure_logging"] = False
    if engine is not None:
        cfg.set_main_option("sqlalchemy.url", engine.url.render_as_string(hide_password=False).replace("%", "%%"))
    return cfg


@contextmanager
def _file_lock(engine: Engine):
    """An exclusive lock on ``<database file>.migrate.lock`` (SQLite; none for :memory:)."""
    db = engine.url.database
    if not db or db == ":memory:":
        yield
        return
    with open(f"{db}.migrate.lock", "a+b") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def upgrade_to_head(engine: Engine) -> None:
    """Bring the database behind ``engine`` to the newest schema revision.

    Several processes (API servers, queue workers) start at once on one database: each takes
    a lock first (PostgreSQL: a transaction advisory lock; SQLite: a lock file beside the
    database), so one applies the migrations and the others then find nothing to do."""
    cfg = alembic_config(engine)
    sqlite = engine.url.get_backend_name() == "sqlite"
    with _file_lock(engine) if sqlite else nullcontext(), engine.begin() as conn:
        if engine.url.get_backend_name() == "postgresql":
            conn.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": MIGRATION_LOCK_KEY})
        cfg.attributes["connection"] = conn
        command.upgrade(cfg, "head")
