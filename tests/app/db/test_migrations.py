"""Migrations: an empty database upgraded to head matches the ORM models exactly."""

from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import inspect, text

from app.db.migrate import upgrade_to_head
from app.db.models import Base
from app.db.session import make_engine
from tests.app.conftest import POSTGRES_URL


@pytest.mark.postgres
def test_postgres_is_configured():
    if not POSTGRES_URL:
        pytest.skip("VMATCH_TEST_POSTGRES_URL is not set: the PostgreSQL variants of the storage and "
                    "API tests are not collected (scripts/ci-postgres.sh runs them)")
    from sqlalchemy import create_engine

    eng = create_engine(POSTGRES_URL)
    with eng.connect() as conn:
        assert "PostgreSQL" in conn.execute(text("SELECT version()")).scalar()
    eng.dispose()


def test_upgrade_of_empty_database_matches_models(database_url):
    engine = make_engine(database_url)
    upgrade_to_head(engine)
    with engine.connect() as conn:
        ctx = MigrationContext.configure(conn, opts={"compare_type": True})
        diff = compare_metadata(ctx, Base.metadata)
        tables = set(inspect(conn).get_table_names())
        version = conn.execute(text("SELECT version_num FROM alembic_version")).scalar()
    engine.dispose()
    assert diff == [], diff
    assert {"galleries", "images", "jobs", "job_inputs", "calibrations", "tunnels", "tunnel_events",
            "tunnel_matches", "fit_descriptors"} <= tables
    assert version == "0006_camera_start"


def test_upgrade_is_idempotent(database_url):
    engine = make_engine(database_url)
    upgrade_to_head(engine)
    upgrade_to_head(engine)  # a restart applies nothing twice
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM alembic_version")).scalar() == 1
    engine.dispose()


def test_sqlite_runs_in_wal_mode_with_foreign_keys(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'sub' / 'v.db'}")
    with engine.connect() as conn:
        assert conn.execute(text("PRAGMA journal_mode")).scalar() == "wal"
        assert conn.execute(text("PRAGMA synchronous")).scalar() == 1  # NORMAL
        assert conn.execute(text("PRAGMA foreign_keys")).scalar() == 1
    engine.dispose()
    assert (tmp_path / "sub" / "v.db").exists()
