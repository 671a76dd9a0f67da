"""``POST /v1/match``: are two images the same vehicle? NMD plus relit previews."""

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile

from app.api.deps import ServicesDep, queue_wait_header
from app.api.routes.fit import BboxField, IntrinsicsField, ModelField, PoseField, SpectrumField, ViewField
from app.schemas import MatchMethod, MatchResponse, error_responses
from app.services.fitting import FitOptions
from app.services.matching import match_uploads
from app.services.uploads import read_upload

router = APIRouter(prefix="/v1", tags=["match"])


@router.post("/match", response_model=MatchResponse, responses=error_responses(400, 404, 413, 422))
def match(
    services: ServicesDep,
    response: Response,
    reference: Annotated[UploadFile, File(description="reference image")],
    target: Annotated[UploadFile, File(description="target image")],
    spectrum: SpectrumField = "visible",
    reference_bbox: BboxField = None,
    target_bbox: BboxField = None,
    reference_intrinsics: IntrinsicsField = None,
    target_intrinsics: IntrinsicsField = None,
    reference_model: ModelField = None,
    reference_pose: PoseField = None,
    target_model: ModelField = None,
    target_pose: PoseField = None,
    reference_view: ViewField = None,
    target_view: ViewField = None,
    method: Annotated[MatchMethod, Form(description="comparison method (the paper's variants)")] = "full",
):
    """Compare two vehicle images by relighting: both are fitted and the reference is relit into
    the target's pose and lighting. Answers the NMD (lower = more alike), the calibrated
    ``decision`` and ``p_same``, both fits and preview URLs (relit, target re-rendered)."""
    with services.fit_gate.reserve():  # its place in line: served in arrival order
        ref = read_upload(reference, services.settings.max_pixels, "reference")
        tgt = read_upload(target, services.settings.max_pixels, "target")
        ref_opts = FitOptions(
            spectrum, reference_bbox, reference_intrinsics, reference_model, reference_pose, reference_view
        )
        tgt_opts = FitOptions(spectrum, target_bbox, target_intrinsics, target_model, target_pose, target_view)
        answer = match_uploads(services, ref, tgt, ref_opts, tgt_opts, method=method)
    return queue_wait_header(response, services, answer)
