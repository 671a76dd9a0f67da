"""``GET /v1/jobs/{id}``: progress and outcome of an enrollment job."""

from fastapi import APIRouter

from app.api.deps import SessionDep
from app.schemas import JobOut, error_responses
from app.services.jobs import get_job, job_record

router = APIRouter(prefix="/v1", tags=["jobs"])


@router.get("/jobs/{job_id}", response_model=JobOut, response_model_exclude_none=True, responses=error_responses(404))
def job(job_id: str, session: SessionDep):
    """An enrolment job: its state (queued, running, done, failed), progress (``done`` of
    ``total``), ``result`` once done and ``error`` once failed."""
    return job_record(get_job(session, job_id))
