"""``POST /v1/recognize``: rank the galleries for a probe image (best first)."""

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile

from app.api.deps import ServicesDep, queue_wait_header
from app.api.routes.fit import BboxField, IntrinsicsField, ModelField, PoseField, SpectrumField, ViewField
from app.schemas import MatchMethod, RecognizeResponse, error_responses
from app.services.fitting import FitOptions
from app.services.matching import recognize_upload
from app.services.uploads import read_upload

router = APIRouter(prefix="/v1", tags=["recognize"])


@router.post("/recognize", response_model=RecognizeResponse, responses=error_responses(400, 404, 413, 422))
def recognize(
    services: ServicesDep,
    response: Response,
    probe: Annotated[UploadFile, File(description="the image to recognise")],
    spectrum: SpectrumField = "visible",
    bbox: BboxField = None,
    intrinsics: IntrinsicsField = None,
    model: ModelField = None,
    pose: PoseField = None,
    view: ViewField = None,
    top_k: Annotated[int, Form(ge=1, le=100, description="how many galleries to return")] = 5,
    method: Annotated[MatchMethod, Form(description="comparison method (the paper's variants)")] = "full",
):
    """Recognise a probe image among the galleries of its spectrum: the probe is fitted, the
    galleries are ranked as whole vehicles by all the evidence (the full method: NMD, paint,
    shape, detail fused, app.services.evidence) or by their best NMD (the paper's methods;
    lowest first), the first ``top_k`` with relit previews, each with the calibrated decision,
    and ``open_set`` says whether the probe's vehicle is enrolled at all."""
    with services.fit_gate.reserve():  # its place in line: served in arrival order
        upload = read_upload(probe, services.settings.max_pixels, "probe")
        answer = recognize_upload(
            services, upload, FitOptions(spectrum, bbox, intrinsics, model, pose, view), top_k, method
        )
    return queue_wait_header(response, services, answer)
