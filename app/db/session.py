"""Database engine and sessions.

SQLite (the embedded default) runs in WAL mode with ``synchronous=NORMAL``: readers never
block the writer, and a commit is durable once the WAL is checkpointed; a power cut (not a
process crash) can lose the last commits but never corrupts the file. Foreign keys are
switched on per connection (SQLite leaves them off) so deleting a gallery deletes its images.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker


def make_engine(url: str) -> Engine:
    """An SQLAlchemy engine for ``url``; creates the folder of an SQLite file."""
    u = make_url(url)
    if u.get_backend_name() == "sqlite":
        if u.database and u.database != ":memory:":
            Path(u.database).parent.mkdir(parents=True, exist_ok=True)
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30})

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_conn, _record):  # every new connection
            cur = dbapi_conn.cursor()
            # A new database only (a no-op later): 16 KB pages hold two or three ~6.5 KB
            # descriptor rows each, where 4 KB pages would spill every one into an overflow page.
            cur.execute("PRAGMA page_size=16384")
            cur.execute("PRAGMA journal_mode=WAL")
            cur.execute("PRAGMA synchronous=NORMAL")
            cur.execute("PRAGMA foreign_keys=ON")
            cur.execute("PRAGMA busy_timeout=30000")
            cur.close()

        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=10, max_overflow=20)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(bind=engine, expire_on_commit=False)
