"""ORM models: galleries, enrolled images, jobs, the uploads a job still has to process, and the
streaming handover (tunnels, their cameras, detections, camera-pair matcher states, final matches).

An ``Image`` row is written in one transaction after its fit succeeded, holding everything
recognition needs: the original bytes (so a fit can be redone by a later engine), a small
thumbnail, the contract's fit JSON and ``Fit.dumps()`` (albedo map, pose, lighting); its
``FitDescriptor`` row (written in the same transaction) is what recognition at scale searches.
"""

from __future__ import annotations

import uuid
from datetime import UTC, datetime

from sqlalchemy import (
    JSON,
    DateTime,
    Float,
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
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC datetime on every backend (SQLite stores no zone: it is put back
    on read, so 2026-01-02 03:04:05 reads as 2026-01-02T03:04:05+00:00)."""

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
        return None if value is None else value.astimezone(UTC)

    def process_result_value(self, value, dialect):
        if value is not None and value.tzinfo is None:
            value = value.replace(tzinfo=UTC)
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

    images: Mapped[list[Image]] = relationship(
        back_populates="gallery", cascade="all, delete-orphan", passive_deletes=True
    )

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
    # The fit's evidence (engine.evidence.store: paint, shape, detail), computed at enrolment so
    # a ranking reads it instead of recomputing; NULL for images enrolled before revision 0008.
    evidence: Mapped[bytes | None] = deferred(mapped_column(LargeBinary, nullable=True))
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)
    # The enrollment job and input position that wrote the row (NULL for a single upload): a
    # retried job finds what an earlier attempt committed, and the unique pair makes a second
    # write of one input fail instead of enrolling the image twice.
    job_id: Mapped[str | None] = mapped_column(String(32), nullable=True)
    job_position: Mapped[int | None] = mapped_column(Integer, nullable=True)

    gallery: Mapped[Gallery] = relationship(back_populates="images")
    descriptor: Mapped[FitDescriptor | None] = relationship(
        cascade="all, delete-orphan", passive_deletes=True, uselist=False
    )

    __table_args__ = (
        Index("ix_images_gallery_id", "gallery_id"),
        Index("ix_images_spectrum", "spectrum"),
        UniqueConstraint("job_id", "job_position", name="uq_images_job_position"),
    )


class FitDescriptor(Base):
    """What recognition at scale reads of an enrolled image (engine.retrieval): ``vector`` the
    descriptor (float32 little-endian, D values), ``compact`` the CompactFit (about 5 KB). ``seq``
    only grows (never reused), so an index that has read up to seq s refreshes with
    ``seq > s``; deleting the image deletes its row (ON DELETE CASCADE)."""

    __tablename__ = "fit_descriptors"

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    image_id: Mapped[str] = mapped_column(ForeignKey("images.id", ondelete="CASCADE"), nullable=False)
    spectrum: Mapped[str] = mapped_column(String(16), nullable=False)
    model: Mapped[str] = mapped_column(String(64), nullable=False)
    vector: Mapped[bytes] = mapped_column(LargeBinary, nullable=False)
    compact: Mapped[bytes] = deferred(mapped_column(LargeBinary, nullable=False))

    __table_args__ = (
        UniqueConstraint("image_id", name="uq_fit_descriptors_image_id"),
        Index("ix_fit_descriptors_spectrum_seq", "spectrum", "seq"),
        {"sqlite_autoincrement": True},
    )


class Job(Base):
    """Long work (enrolling several images) with progress; states queued|running|done|failed.

    ``backend`` is the runner that owns it (``thread``: the server process; ``celery``: a
    worker). A queue worker holds a lease while it runs the job (``worker``, ``lease_until``,
    renewed by a heartbeat); ``attempts`` counts the workers that claimed it. An expired lease
    means the worker died: another may claim the job and go on where the last commit ended.
    """

    __tablename__ = "jobs"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    kind: Mapped[str] = mapped_column(String(32), nullable=False)
    state: Mapped[str] = mapped_column(String(16), nullable=False, default="queued")
    gallery_id: Mapped[str | None] = mapped_column(ForeignKey("galleries.id", ondelete="SET NULL"), nullable=True)
    done: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    total: Mapped[int] = mapped_column(Integer, nullable=False, default=0)
    result: Mapped[dict | None] = mapped_column(JSON, nullable=True)
    error: Mapped[str | None] = mapped_column(Text, nullable=True)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)
    updated_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow, onupdate=utcnow)
    backend: Mapped[str] = mapped_column(String(16), nullable=False, default="thread", server_default="thread")
    worker: Mapped[str | None] = mapped_column(String(200), nullable=True)
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime(), nullable=True)
    attempts: Mapped[int] = mapped_column(Integer, nullable=False, default=0, server_default="0")

    inputs: Mapped[list[JobInput]] = relationship(
        cascade="all, delete-orphan", passive_deletes=True, order_by="JobInput.position"
    )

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


class Tunnel(Base):
    """A chain of cameras along one road (streaming handover, app.services.tunnels)."""

    __tablename__ = "tunnels"

    id: Mapped[str] = mapped_column(String(32), primary_key=True, default=new_id)
    name: Mapped[str] = mapped_column(String(200), nullable=False)
    options: Mapped[dict] = mapped_column(JSON, nullable=False, default=dict)  # speeds, step, directions
    created_at: Mapped[datetime] = mapped_column(UTCDateTime(), nullable=False, default=utcnow)


class TunnelCamera(Base):
    """One camera of a tunnel: its label, place along the road (metres), clock (the latest
    event time it has reported, heartbeats included) and start (the earliest time of its first
    post, heartbeats included: a vehicle that passed before it was never seen)."""

    __tablename__ = "tunnel_cameras"

    tunnel_id: Mapped[str] = mapped_column(ForeignKey("tunnels.id", ondelete="CASCADE"), primary_key=True)
    camera: Mapped[str] = mapped_column(String(100), primary_key=True)
    position_m: Mapped[float] = mapped_column(Float, nullable=False)
    clock: Mapped[float | None] = mapped_column(Float, nullable=True)
    started_t: Mapped[float | None] = mapped_column(Float, nullable=True)


class TunnelEvent(Base):
    """A detection: camera, the camera's own label, time (s), measured speed, signatures (D x N
    float32, little-endian), the stage-2 measurements and, when posted as an image, the crop."""

    __tablename__ = "tunnel_events"

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    tunnel_id: Mapped[str] = mapped_column(ForeignKey("tunnels.id", ondelete="CASCADE"), nullable=False)
    camera: Mapped[str] = mapped_column(String(100), nullable=False)
    label: Mapped[str] = mapped_column(String(200), nullable=False)
    t: Mapped[float] = mapped_column(Float, nullable=False)
    speed_kmh: Mapped[float | None] = mapped_column(Float, nullable=True)
    signature: Mapped[bytes] = mapped_column(LargeBinary, nullable=False)
    sig_shape: Mapped[list] = mapped_column(JSON, nullable=False)
    extras: Mapped[dict] = mapped_column(JSON, nullable=False, default=dict)
    crop: Mapped[bytes | None] = deferred(mapped_column(LargeBinary, nullable=True))
    received_at: Mapped[float] = mapped_column(Float, nullable=False)

    __table_args__ = (
        UniqueConstraint("tunnel_id", "camera", "label", name="uq_tunnel_events_label"),
        Index("ix_tunnel_events_camera_t", "tunnel_id", "camera", "t"),
    )


class TunnelPair(Base):
    """The online matcher's state of one camera pair (model, last step, clocks), written in the
    same transaction as the matches that step made final."""

    __tablename__ = "tunnel_pairs"

    tunnel_id: Mapped[str] = mapped_column(ForeignKey("tunnels.id", ondelete="CASCADE"), primary_key=True)
    upstream: Mapped[str] = mapped_column(String(100), primary_key=True)
    downstream: Mapped[str] = mapped_column(String(100), nullable=False)
    state: Mapped[dict] = mapped_column(JSON, nullable=False)


class TunnelMatch(Base):
    """A final decision for a downstream detection: its upstream partner (NULL = no match).
    The unique constraints make a detection decided once and a partner taken once."""

    __tablename__ = "tunnel_matches"

    seq: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    tunnel_id: Mapped[str] = mapped_column(ForeignKey("tunnels.id", ondelete="CASCADE"), nullable=False)
    up_camera: Mapped[str] = mapped_column(String(100), nullable=False)
    up_label: Mapped[str | None] = mapped_column(String(200), nullable=True)
    down_camera: Mapped[str] = mapped_column(String(100), nullable=False)
    down_label: Mapped[str] = mapped_column(String(200), nullable=False)
    t: Mapped[float] = mapped_column(Float, nullable=False)
    cost: Mapped[float] = mapped_column(Float, nullable=False)
    confidence: Mapped[float] = mapped_column(Float, nullable=False)
    score: Mapped[float] = mapped_column(Float, nullable=False)
    stage: Mapped[int] = mapped_column(Integer, nullable=False)
    window_end: Mapped[float] = mapped_column(Float, nullable=False)
    decided_at: Mapped[float] = mapped_column(Float, nullable=False)
    # engine.handover.evidence of the decision (timing z, nats per term, margin); NULL for
    # matches stored before revision 0007
    evidence: Mapped[dict | None] = mapped_column(JSON, nullable=True)

    __table_args__ = (
        UniqueConstraint("tunnel_id", "down_camera", "down_label", name="uq_tunnel_matches_down"),
        UniqueConstraint("tunnel_id", "up_camera", "up_label", name="uq_tunnel_matches_up"),
        Index("ix_tunnel_matches_tunnel_seq", "tunnel_id", "seq"),
    )
