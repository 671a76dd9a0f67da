"""ORM models: galleries, enrolled images, jobs and the uploads a job still has to process.

An ``Image`` row is written in one transaction after its fit succeeded, holding everything
recognition needs: the original bytes (so a fit can be redone by a later engine), a small
thumbnail, the contract's fit JSON and ``Fit.dumps()`` (albedo map, pose, lighting).
"""

from __future__ import annotations

import uuid
from datetime import datetime, timezone

from sqlalchemy import (
    JSON,
    DateTime,
    ForeignKey,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    Text,
    TypeDecorator,
    UniqueConstraint,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, deferred, mapped_column, relationship

# Stable constraint names so Alembic migrations are the same on SQLite and PostgreSQL.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


def new_id() -> str:
    """A random 32-hex-digit id (uuid4), e.g. '3f2a...'; never reused, safe in URLs."""
    return uuid.uuid4().hex


def utcnow() -> datetime:
    return datetime.now(timezone.utc)


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC datetime on every backend (SQLite stores no zone: it is put back
    on read, so 2026-01-02 03:04:05 reads as 2026-01-02T03:04:05+00:00)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return None if value is None else value.astimezone(timezone.utc)

    def process_result_value(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=timezone.utc)
        return value


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)


class Gallery(Base):
    """One physical vehicle (or any named group of images) of one spectrum."""

    __tablename__ = "galleries"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200), nullable=False)
    spectrum: Mapped[str] = mapped_column(String(16), nullable=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)

    images: Mapped[list["Image"]] = relationship(back_populates="gallery", cascade="all, delete-orphan",
                                                 passive_deletes=True)

    __table_args__ = (UniqueConstraint("name"),)


class Image(Base):
    """An enrolled image: original bytes, thumbnail, fit JSON and the serialised Fit."""

    __tablename__ = "images"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    gallery_id: Mapped[str] = mapped_column(ForeignKey("galleries.id", ondelete="CASCADE"), nullable=False)
    spectrum: Mapped[str] = mapped_column(String(16), nullable=False)
    filename: Mapped[str] = mapped_column(String(255), nullable=False, default="")
    media_type: Mapped[str] = mapped_column(String(32), nullable=False)
    sha256: Mapped[str] = mapped_column(String(64), nullable=False)
    width: Mapped[int] = mapped_column(Integer, nullable=False)
    height: Mapped[int] = mapped_column(Integer, nullable=False)
    fit_json: Mapped[dict] = mapped_column(JSON, nullable=False)
    # Large columns load only when asked for (listing and ranking never need them all).
    fit_blob: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    original: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    thumbnail: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)

    gallery: Mapped[Gallery] = relationship(back_populates="images")

    __table_args__ = (
        Index("ix_images_gallery_id", "gallery_id"),
        Index("ix_images_spectrum", "spectrum"),
    )


class Job(Base):
    """Long work (enrolling several images) with progress; states queued|running|done|failed."""

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    kind: Mapped[str] = mapped_column(String(32), nullable=False)
    state: Mapped[str] = mapped_column(String(16), nullable=False, default="queued")
    gallery_id: Mapped[str | None] = mapped_column(ForeignKey("galleries.id", ondelete="SET NULL"),
                                                   nullable=True)
    done: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    total: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    result: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow,
                                                 onupdate=utcnow)

    inputs: Mapped[list["JobInput"]] = relationship(cascade="all, delete-orphan", passive_deletes=True,
                                                    order_by="JobInput.position")

    __table_args__ = (Index("ix_jobs_state", "state"),)


class JobInput(Base):
    """One upload a job still has to process; kept in the database (not in memory) so that a
    worker in another process could take the job, and deleted when the job ends."""

    __tablename__ = "job_inputs"

    job_id: Mapped[str] = mapped_column(ForeignKey("jobs.id", ondelete="CASCADE"), primary_key=True)
    position: Mapped[int] = mapped_column(Integer, primary_key=True)
    filename: Mapped[str] = mapped_column(String(255), nullable=False, default="")
    data: Mapped[bytes] = mapped_column(LargeBinary, nullable=False)
    options: Mapped[dict] = mapped_column(JSON, nullable=False, default=dict)


class CalibrationRecord(Base):
    """A calibration a user uploaded (``PUT /v1/calibrations/{spectrum}``): the newest row of a
    spectrum is the one in force, over ``VMATCH_CALIBRATION_FILE`` and the packaged default.
    ``record`` is the engine.decision.calibration JSON, checked before it is stored."""

    __tablename__ = "calibrations"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    spectrum: Mapped[str] = mapped_column(String(16), nullable=False)
    record: Mapped[dict] = mapped_column(JSON, nullable=False)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)

    __table_args__ = (Index("ix_calibrations_spectrum", "spectrum"),)
