"""Settings of the web service, read from ``VMATCH_``-prefixed environment variables.

Example: ``VMATCH_MAX_BODY_MB=5 VMATCH_API_KEY=s3cret vmatch serve`` caps request bodies at
5 MB and requires ``X-API-Key: s3cret`` on POST/DELETE calls to galleries and images.
"""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.core.guards import LOOPBACK_HOSTS
from engine import __version__ as _engine_version  # noqa: F401  (re-exported below)

VERSION = _engine_version


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="VMATCH_", extra="ignore")

    data_dir: Path = Field(Path("vmatch-data"), description="folder for the SQLite database and previews")
    database_url: str | None = Field(
        None,
        description="SQLAlchemy URL; default sqlite:///<data_dir>/vmatch.db "
        "(e.g. postgresql+psycopg://user:pw@host/db)",
    )
    api_key: str | None = Field(None, description="when set, POST/DELETE on galleries and images need X-API-Key")
    max_body_mb: float = Field(20.0, gt=0, description="largest accepted request body, in megabytes")
    max_image_megapixels: float = Field(40.0, gt=0, description="largest accepted image, in megapixels")
    max_images_per_request: int = Field(64, ge=1, description="most image parts in one enrollment request")
    job_workers: int = Field(2, ge=1, description="threads running enrollment jobs (job_backend=thread)")
    job_backend: Literal["thread", "celery"] = Field(
        "thread",
        description="where enrollment jobs run: 'thread' (in the server process, one server per "
        "database) or 'celery' (sent to VMATCH_BROKER_URL, run by `vmatch worker` processes)",
    )
    broker_url: str = Field("redis://127.0.0.1:6379/0", description="the Celery broker (Redis) for job_backend=celery")
    job_queue: str = Field(
        "vmatch",
        pattern=r"^[A-Za-z0-9_.-]{1,64}$",
        description="the queue jobs are sent to (deployments sharing one Redis use their own)",
    )
    job_lease_s: float = Field(
        30.0,
        ge=1,
        description="a queue worker's lease on its job, renewed every third of "
        "it; a worker silent this long is taken for dead",
    )
    job_max_attempts: int = Field(3, ge=1, description="workers that may take a job up before it ends failed")
    job_requeue_s: float = Field(
        600.0, ge=1, description="a queued job unchanged this long is sent again (a message the broker lost)"
    )
    job_visibility_s: float = Field(
        3600.0,
        ge=10,
        description="Redis hands an unacknowledged job message to "
        "another worker after this (a backstop: leases "
        "recover faster)",
    )
    store_dir: Path | None = Field(
        None, description="root of the file store every process shares (previews); default: the data folder"
    )
    calibration_ttl_s: float = Field(
        1.0,
        ge=0,
        description="how long a process trusts its calibration before "
        "checking the database for one another process put",
    )
    fit_cache_size: int = Field(
        2000,
        ge=0,
        description="deserialised fits kept in memory, by image id (about 1.1 MB each, 5.6 MB with template views)",
    )
    preload_fits: bool = Field(
        True,
        description="at start, load the stored fits into the cache in the background so the first recognition is fast",
    )
    retrieval_candidates: int = Field(
        300, ge=1, description="recognition at scale: enrolled fits the descriptor index hands to the full NMD re-rank"
    )
    retrieval_min_images: int = Field(
        2000,
        ge=0,
        description="below this many enrolled images of a spectrum, "
        "recognition ranks every one exhaustively (the reference path)",
    )
    store_full_fits: bool = Field(
        True,
        description="keep each enrolled image's full Fit.dumps() (~380 KB, "
        "~1.8 MB with template views); "
        "false keeps only its compact fit (~6 KB), which every ranking then uses "
        "(method no_illumination needs full fits)",
    )
    template_views: bool = Field(
        True,
        description="match, recognize and enrollment also fit every searched image "
        "under each car template; pairs whose templates were close calls are compared "
        "under all of them (engine.matching.template_views; about 2 s more a fit)",
    )
    adapted_shape: bool = Field(
        False,
        description="the pose search also tries the two leading templates "
        "stretched 1.2x and 1.4x in height, and the fit reports the height that won "
        "(engine.templates.shape; off: measured, it fits vehicles unlike our templates "
        "better and ranks located ones better, but costs ranking with boxes on two sets)",
    )
    max_previews: int = Field(2000, ge=10, description="preview PNGs kept on disk; the oldest go first")
    thumbnail_px: int = Field(160, ge=32, le=1024, description="longest side of gallery thumbnails")
    calibration_file: Path | None = Field(
        None,
        description="calibration (JSON, as `vmatch evaluate verification --save-calibration` writes) for "
        "visible images; default: the packaged one. An upload (PUT /v1/calibrations/visible) "
        "takes precedence",
    )
    nir_calibration_file: Path | None = Field(None, description="the same for nir images")
    evidence: bool = Field(
        True,
        description="the full method's matches and recognitions are decided by all the evidence "
        "(NMD, paint colour, shape and detail cues fused: engine.evidence) and recognition ranks "
        "galleries as whole vehicles by it; false: the NMD calibration and the lowest NMD, as the "
        "paper's methods always are",
    )
    evidence_file: Path | None = Field(
        None,
        description="evidence model (JSON, as `vmatch evaluate verification --save-evidence` writes) "
        "for visible images; default: the packaged one",
    )
    nir_evidence_file: Path | None = Field(None, description="the same for nir images")
    reports_dir: Path = Field(
        Path("reports"), description="evaluation reports served at /reports/ (what `vmatch evaluate` writes)"
    )
    templates_dir: str | None = Field(
        None,
        description="extra vehicle templates (OBJ/GLB/PLY + JSON, "
        "engine.templates.mesh_files) the pose search also tries; unset: "
        "the five built-ins only",
    )
    cache_dir: str | None = Field(
        None,
        description="`vmatch evaluate`'s fit cache (default ~/.cache/vmatch/fits) "
        "and the pose library's disk cache (<dir>/pose_library; default ~/.cache/vmatch)",
    )

    allowed_hosts: str | None = Field(
        None,
        max_length=4000,
        description="comma-separated Host names the server answers to ('*' = any, "
        "'*.example.org' = its subdomains); default: the loopback names (localhost, 127.0.0.1, ::1) when no "
        "API key is set, any host when one is. Guards a local server against DNS rebinding",
    )
    fit_workers: int = Field(
        2,
        ge=1,
        le=64,
        description="requests that fit images at once (fit, match, "
        "recognize, one-image enrolment); the others wait in arrival order",
    )
    fit_queue_depth: int = Field(
        8,
        ge=0,
        le=1000,
        description="requests that may wait for a fit slot; past it the service answers 503 with Retry-After",
    )
    fit_max_side: int = Field(
        1600,
        ge=256,
        le=8192,
        description="images longer than this (px) are decoded "
        "reduced and fitted at this long side; results are reported in the image's "
        "own pixels (bounds memory: a 40 MP photo fits in about 0.3 GB)",
    )

    @property
    def trusted_hosts(self) -> list[str]:
        """The Host names served (``allowed_hosts``, or its default)."""
        if self.allowed_hosts and self.allowed_hosts.strip():
            return [h.strip() for h in self.allowed_hosts.split(",") if h.strip()]
        return ["*"] if self.api_key else list(LOOPBACK_HOSTS)

    @property
    def resolved_database_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'vmatch.db').resolve()}"

    @property
    def previews_dir(self) -> Path:
        return (self.store_dir or self.data_dir) / "previews"

    @property
    def max_body_bytes(self) -> int:
        return int(self.max_body_mb * 1_000_000)

    @property
    def max_pixels(self) -> int:
        return int(self.max_image_megapixels * 1_000_000)


def cap_decoder_pixels() -> None:
    """Give OpenCV our pixel limit (``VMATCH_MAX_IMAGE_MEGAPIXELS``) as its own decode cap.

    OpenCV reads ``OPENCV_IO_MAX_IMAGE_PIXELS`` once, when cv2 is imported, so this only acts
    before that; it runs when this module is imported (app.main and ``vmatch serve`` import it
    before anything imports cv2). The header check in app.services.uploads stays the real
    guard; this keeps OpenCV from refusing images the setting allows (or allowing more).
    """
    if "cv2" in sys.modules:
        return
    try:
        mp = float(os.environ.get("VMATCH_MAX_IMAGE_MEGAPIXELS", "40"))
    except ValueError:
        return  # Settings() reports the bad value with a proper message
    os.environ["OPENCV_IO_MAX_IMAGE_PIXELS"] = str(int(mp * 1_000_000))


cap_decoder_pixels()


def configure_engine(settings: Settings) -> None:
    """Hand the engine its folders (it never reads the environment): the user templates
    (``VMATCH_TEMPLATES_DIR``) and the pose library's disk cache (``VMATCH_CACHE_DIR``). The CLI
    and ``Services.start`` call it; a spawned evaluation worker gets the same folders."""
    from engine.pose.library import set_cache_dir
    from engine.templates.registry import set_templates_dir

    set_templates_dir(settings.templates_dir)
    set_cache_dir(settings.cache_dir)


@lru_cache
def get_settings() -> Settings:
    """Settings from the environment (cached; tests build their own Settings instead)."""
    return Settings()
