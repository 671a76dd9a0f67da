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
        pytest.skip(
            "VMATCH_TEST_POSTGRES_URL is not set: the PostgreSQL variants of the storage and "
            "API tests are not collected (scripts/ci-postgres.sh runs them)"
        )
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
    assert {
        "galleries",
        "images",
        "jobs",
        "job_inputs",
        "calibrations",
        "tunnels",
        "tunnel_events",
        "tunnel_matches",
        "fit_descriptors",
    } <= tables
    assert version == "0008_image_evidence"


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


def _at_revision(database_url, revision):
    """An engine on a database upgraded to ``revision``, holding one tunnel 't1', and an open
    transaction (yielded) to store rows of that revision in before the caller upgrades to head."""
    from contextlib import contextmanager

    from alembic import command

    from app.db.migrate import alembic_config

    @contextmanager
    def rows():
        with engine.begin() as conn:
            cfg.attributes["connection"] = conn
            command.upgrade(cfg, revision)
            conn.execute(
                text(
                    "INSERT INTO tunnels (id, name, options, created_at) "
                    "VALUES ('t1', 'A1', '{}', '2026-12-17 00:00:00')"
                )
            )
            yield conn

    engine = make_engine(database_url)
    cfg = alembic_config(engine)
    return engine, rows()


def test_camera_start_is_backfilled_from_the_first_stored_detection(database_url):
    """0006 gives cameras stored before it the time of their first detection (NULL without one)."""
    engine, rows = _at_revision(database_url, "0005_fit_descriptors")
    with rows as conn:
        for cam, pos in (("cam1", 0.0), ("cam2", 500.0), ("cam3", 1000.0)):
            conn.execute(
                text("INSERT INTO tunnel_cameras (tunnel_id, camera, position_m, clock) VALUES ('t1', :c, :p, 50.0)"),
                {"c": cam, "p": pos},
            )
        for cam, label, t in (("cam1", "a", 12.5), ("cam1", "b", 3.25), ("cam2", "c", 30.0)):
            conn.execute(
                text(
                    "INSERT INTO tunnel_events (tunnel_id, camera, label, t, signature, sig_shape, "
                    "extras, received_at) VALUES ('t1', :c, :l, :t, :s, '[4, 2]', '{}', 0.0)"
                ),
                {"c": cam, "l": label, "t": t, "s": b"\0" * 32},
            )
    upgrade_to_head(engine)
    with engine.connect() as conn:
        got = dict(conn.execute(text("SELECT camera, started_t FROM tunnel_cameras ORDER BY camera")).all())
    engine.dispose()
    assert got == {"cam1": 3.25, "cam2": 30.0, "cam3": None}


def test_matches_stored_before_0007_keep_a_null_evidence(database_url):
    """0007 adds ``tunnel_matches.evidence``; matches decided before it keep NULL."""
    engine, rows = _at_revision(database_url, "0006_camera_start")
    with rows as conn:
        conn.execute(
            text(
                "INSERT INTO tunnel_matches (tunnel_id, up_camera, up_label, down_camera, down_label, t, "
                "cost, confidence, score, stage, window_end, decided_at) "
                "VALUES ('t1', 'cam1', 'a', 'cam2', 'b', 30.0, -4.0, 0.99, 1.9, 1, 48.0, 0.0)"
            )
        )
    upgrade_to_head(engine)
    with engine.connect() as conn:
        got = conn.execute(text("SELECT down_label, evidence FROM tunnel_matches")).all()
    engine.dispose()
    assert [tuple(r) for r in got] == [("b", None)]
