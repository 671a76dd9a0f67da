"""Enrolling images into a gallery: fit each, then store it in one transaction of its own.

An image is enrolled whole or not at all: nothing is written until its fit succeeded, and
the image row (bytes, thumbnail, fit JSON, ``Fit.dumps()``, and its descriptor + compact fit for
recognition at scale) is committed together with the job's progress in one transaction.
Several images run as a job (``start_job``): the uploads
are staged in ``job_inputs`` and ``run_enrollment_job(services, job_id)`` works through them,
so the job function needs nothing but the job id.

Idempotent: the runner first claims the job (app.services.leases); an input's staged row is
deleted in the transaction that writes its image (tagged with the job and input position,
unique together), so a job run again after its worker died skips every input already done and
can never enrol one twice. The job's result is read back from those rows, so it lists the
images of every attempt; per-image errors are kept in ``jobs.result`` as they happen.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass

from sqlalchemy import delete, func, select, update
from sqlalchemy.exc import IntegrityError, OperationalError

from app.db.models import Gallery, Image, Job, JobInput, utcnow
from app.services import progress
from app.services.evidence import stored_evidence
from app.services.fitting import FitOptions, fit_json, fit_prepared, fit_upload, prepare_upload, thumbnail_png
from app.services.leases import Heartbeat, claim, hold, release
from app.services.retrieval import descriptor_row
from app.services.uploads import Upload, check_upload
from engine.core.errors import InputError, NotFoundError, VmatchError
from engine.evidence.cues import fit_evidence
from engine.evidence.store import attach_evidence
from engine.matching.fit import Fit
from engine.matching.work_view import parse_bbox
from engine.retrieval.compact import CompactFit

log = logging.getLogger("vmatch.enrollment")


@dataclass(frozen=True)
class EnrollOptions:
    per_image: list[FitOptions]

    @classmethod
    def build(
        cls,
        gallery: Gallery,
        uploads: list[Upload],
        *,
        bboxes: list[str] | None,
        spectrum: str | None,
        intrinsics: str | None,
        model: str | None,
        pose: str | None,
        view: str | None = None,
    ) -> EnrollOptions:
        """Per-image fit options; one bbox serves every image, else one per image in order (a
        blank one in that list: that image is fitted without a box)."""
        if spectrum is not None and spectrum != gallery.spectrum:
            raise InputError(
                f"gallery {gallery.name!r} holds {gallery.spectrum} images; a {spectrum} image cannot be enrolled in it"
            )
        given = list(bboxes or [])
        if len(uploads) > 1 and len(given) == len(uploads):  # one per image: a blank one means "no box"
            boxes: list[str | None] = [b if b is not None and b.strip() else None for b in given]
        else:
            boxes = [b for b in given if b is not None and b.strip()]
        if len(boxes) not in (0, 1, len(uploads)):
            raise InputError(
                f"send one bbox for all images or one per image: got {len(boxes)} for {len(uploads)} images"
            )
        if len(boxes) <= 1:
            boxes = [boxes[0] if boxes else None] * len(uploads)
        for b, u in zip(boxes, uploads):  # refuse a bad box now, not inside a job
            parse_bbox(b, u.info.width, u.info.height)
        return cls([FitOptions(gallery.spectrum, b, intrinsics, model, pose, view) for b in boxes])


def _image_row(gallery_id: str, upload: Upload, fit: Fit, image, settings) -> Image:
    """The Image row with its FitDescriptor (app.services.retrieval), committed together; the
    full fit blob is empty under ``VMATCH_STORE_FULL_FITS=false`` (the compact fit stands in)."""
    return Image(
        gallery_id=gallery_id,
        spectrum=fit.spectrum,
        filename=upload.filename[:255],
        media_type=upload.info.media_type,
        sha256=upload.sha256,
        width=upload.info.width,
        height=upload.info.height,
        fit_json=fit_json(fit),
        fit_blob=fit.dumps() if settings.store_full_fits else b"",
        original=upload.data,
        thumbnail=thumbnail_png(image, settings.thumbnail_px),
        evidence=stored_evidence(fit),  # app.services.evidence: read by every later ranking
        descriptor=descriptor_row(fit),
    )


def _ranked_form(services, fit: Fit, row: Image):
    """What the exhaustive ranking of this process holds for the new image: the fit as stored."""
    if services.settings.store_full_fits:
        return fit
    compact = CompactFit.loads(row.descriptor.compact)
    attach_evidence(compact, row.evidence)
    return compact


def enroll_one(services, gallery_id: str, upload: Upload, opts: FitOptions) -> dict:
    """Fit one upload (in a slot of the fit gate, app.services.fit_gate) and commit it; returns
    ``{"id", "fit"}``."""
    prepared = prepare_upload(upload, opts, services.settings)
    with services.fit_gate.slot():
        fit, image = fit_prepared(prepared, services.settings, template_views=True)
        fit_evidence(fit)  # its paint, shape and detail (~0.3 s, memoised): fitting work, inside the gate
    progress.stage("store")  # app.services.progress: the stages a client can follow
    row = _image_row(gallery_id, upload, fit, image, services.settings)
    gone = NotFoundError(f"gallery {gallery_id!r} was deleted while the image was being fitted")
    try:
        with services.sessions.begin() as s:
            if s.get(Gallery, gallery_id) is None:
                raise gone
            s.add(row)
    except IntegrityError:  # deleted between the check and the commit
        raise gone from None
    services.fit_cache.put(row.id, _ranked_form(services, fit, row))
    return {"id": row.id, "fit": row.fit_json}


def start_job(services, gallery_id: str, uploads: list[Upload], opts: EnrollOptions) -> str:
    """Stage the uploads, record a queued job, hand it to the runner; returns the job id."""
    progress.begin("enrol", len(uploads))
    try:
        with services.sessions.begin() as s:
            job = Job(
                kind="enroll",
                state="queued",
                gallery_id=gallery_id,
                done=0,
                total=len(uploads),
                backend=services.runner.backend,
            )
            s.add(job)
            s.flush()
            for i, (u, o) in enumerate(zip(uploads, opts.per_image)):
                s.add(
                    JobInput(
                        job_id=job.id,
                        position=i,
                        filename=u.filename[:255],
                        data=u.data,
                        options={
                            "spectrum": o.spectrum,
                            "bbox": o.bbox,
                            "intrinsics": o.intrinsics,
                            "model": o.model,
                            "pose": o.pose,
                            "view": o.view,
                        },
                    )
                )
            job_id = job.id
    except IntegrityError:  # the gallery was deleted since the request read it
        raise NotFoundError(f"gallery {gallery_id!r} does not exist") from None
    progress.hand_over(services, job_id)  # the job thread goes on with the request's tracker
    services.runner.submit(run_enrollment_job, services, job_id)
    return job_id


def run_enrollment_job(services, job_id: str) -> None:
    """Work through a job's staged uploads (any worker that has ``services`` can run it)."""
    try:
        with progress.attached(progress.job_tracker(services, job_id), job=True):
            _run(services, job_id)
    except Exception as exc:  # a bug, or the database went away: the job must still end
        log.exception("enrollment job %s crashed", job_id)
        if services.runner.lease_s is not None and isinstance(exc, OperationalError):
            return  # a queue job: its lease runs out and another attempt goes on (the reaper)
        # Only the owner ends it: a queue runner that lost the job meanwhile must leave the new
        # owner be (the embedded runner's process owns all its jobs, claimed or not yet).
        with services.sessions.begin() as s:
            if services.runner.lease_s is None or hold(s, job_id, services.runner.worker_id):
                n = s.execute(
                    update(Job)
                    .where(Job.id == job_id, Job.state.in_(("queued", "running")))
                    .values(
                        state="failed",
                        lease_until=None,
                        updated_at=utcnow(),
                        error=f"The job stopped on an internal error ({type(exc).__name__}); it is logged.",
                    )
                    .execution_options(synchronize_session=False)
                ).rowcount
                if n:
                    s.execute(delete(JobInput).where(JobInput.job_id == job_id))


def _run(services, job_id: str) -> None:
    runner = services.runner
    me = runner.worker_id
    c = claim(services.sessions, job_id, me, runner.lease_s, runner.max_attempts)
    if c.status == "exhausted":
        fail_exhausted(services, job_id)
        return
    if c.status != "claimed":  # ended, or a live worker has it (a duplicate message)
        log.info("job %s not run here: %s", job_id, c.status)
        return
    with services.sessions() as s:
        job = s.get(Job, job_id)
        gallery_id, total = job.gallery_id, job.total
    if runner.lease_s is None:
        _work(services, job_id, gallery_id, total, threading.Event())
        return
    with Heartbeat(services.sessions, job_id, me, runner.lease_s) as beat:
        _work(services, job_id, gallery_id, total, beat.lost)


def _work(services, job_id: str, gallery_id: str | None, total: int, lost: threading.Event) -> None:
    """Enrol the inputs still staged, in order; each image, its progress and the staged input's
    removal commit together, and only while this runner still owns the job (``lost`` unset and
    ``hold`` first in the transaction), so a retry skips exactly what an earlier attempt committed."""
    runner, me = services.runner, services.runner.worker_id
    for position in range(total):
        if lost.is_set():
            log.warning("job %s: lease lost to another worker; stopping without writing", job_id)
            return
        if runner.stopping:
            if runner.lease_s is not None:  # a queue worker stopping: another goes on from here
                if release(services.sessions, job_id, me):
                    runner.submit(run_enrollment_job, services, job_id)
                return
            n = _enrolled_count(services, job_id)
            _finish(
                services,
                job_id,
                "failed",
                f"The server was stopped after {position} of {total} images "
                f"({n} enrolled); send the remaining images again.",
            )
            return
        with services.sessions() as s:
            item = s.get(JobInput, (job_id, position))
            if item is None:  # done by an earlier attempt
                continue
            data, filename, options = item.data, item.filename, dict(item.options)
        try:
            upload = check_upload(data, filename, services.settings.max_pixels)
            opts = FitOptions(**options)
            fit, image = fit_upload(upload, opts, services.settings, template_views=True)
            progress.stage("store")
            row = _image_row(gallery_id, upload, fit, image, services.settings)
            row.job_id, row.job_position = job_id, position
        except VmatchError as exc:
            error = {"index": position, "filename": filename, "detail": str(exc)}
            with services.sessions.begin() as s:
                if not hold(s, job_id, me):
                    return
                job = s.get(Job, job_id)
                errors = list((job.result or {}).get("errors", [])) + [error]
                job.result = {"images": [], "errors": errors}  # a new dict: the JSON column sees it
                job.done = position + 1
                s.execute(delete(JobInput).where(JobInput.job_id == job_id, JobInput.position == position))
            continue
        # One transaction: the image, the progress and the staged upload's removal.
        gone = False
        try:
            with services.sessions.begin() as s:
                if not hold(s, job_id, me):
                    return
                job = s.get(Job, job_id)
                if gallery_id is None or s.get(Gallery, gallery_id) is None:
                    gone = True
                else:
                    s.add(row)
                    s.execute(delete(JobInput).where(JobInput.job_id == job_id, JobInput.position == position))
                    job.done = position + 1
                    job.updated_at = utcnow()
        except IntegrityError:
            # The gallery went between the check and the commit - or this input's image exists
            # already (an attempt that no longer owned the job wrote it): then go on.
            with services.sessions() as s:
                if s.scalar(select(Image.id).where(Image.job_id == job_id, Image.job_position == position)):
                    continue
            gone = True
        if gone:
            _finish(services, job_id, "failed", "The gallery was deleted while its images were being enrolled.")
            return
        services.fit_cache.put(row.id, _ranked_form(services, fit, row))
    result = _result(services, job_id)
    if result["images"]:
        _finish(services, job_id, "done", None)
    else:
        first = result["errors"][0]["detail"] if result["errors"] else "no images"
        _finish(services, job_id, "failed", f"None of the {total} images could be enrolled; the first problem: {first}")


def _enrolled_count(services, job_id: str) -> int:
    with services.sessions() as s:
        return s.scalar(select(func.count()).select_from(Image).where(Image.job_id == job_id))


def _result(services, job_id: str) -> dict:
    """What the job did, from the database (every attempt's images and per-image errors)."""
    with services.sessions() as s:
        job = s.get(Job, job_id)
        errors = list((job.result or {}).get("errors", [])) if job is not None else []
        rows = s.execute(
            select(Image.id, Image.filename, Image.fit_json).where(Image.job_id == job_id).order_by(Image.job_position)
        ).all()
    return {"images": [{"id": i, "filename": f, "fit": j} for i, f, j in rows], "errors": errors}


def fail_exhausted(services, job_id: str) -> None:
    """End a job that was cut off ``max_attempts`` times (each time its worker stopped)."""
    with services.sessions() as s:
        job = s.get(Job, job_id)
        if job is None:
            return
        done, total, attempts = job.done, job.total, job.attempts
    _finish(
        services,
        job_id,
        "failed",
        f"The job's worker stopped before it finished, {attempts} time(s), the most allowed "
        f"(VMATCH_JOB_MAX_ATTEMPTS); {done} of {total} images were processed; "
        f"send the remaining images again.",
        owner=None,
    )


def _finish(services, job_id: str, state: str, error: str | None, owner: str | None = "runner") -> None:
    """Record the outcome and drop the staged inputs; only the owning runner may (``owner``
    None: whoever ends a job nobody owns any more)."""
    result = _result(services, job_id)
    with services.sessions.begin() as s:
        if owner is not None and not hold(s, job_id, services.runner.worker_id):
            return
        job = s.get(Job, job_id)
        if job is None or job.state in ("done", "failed"):
            return
        job.state = state
        job.error = error
        job.result = result
        job.updated_at = utcnow()
        job.lease_until = None
        s.execute(delete(JobInput).where(JobInput.job_id == job_id))


def enrolled_ids(session, spectrum: str) -> list[tuple[str, str, str]]:
    """(image id, gallery id, gallery name) of every enrolled image of ``spectrum``."""
    q = (
        select(Image.id, Image.gallery_id, Gallery.name)
        .join(Gallery, Gallery.id == Image.gallery_id)
        .where(Image.spectrum == spectrum)
        .order_by(Image.gallery_id, Image.id)
    )
    return [tuple(r) for r in session.execute(q).all()]
