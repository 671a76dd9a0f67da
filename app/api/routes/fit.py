"""``POST /v1/fit``: fit one image; answers the fit result plus preview URLs."""

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile

from app.api.deps import ServicesDep, queue_wait_header
from app.schemas import FitResponse, Spectrum, error_responses
from app.services.fitting import FitOptions, fit_json, fit_prepared, fit_previews, prepare_upload
from app.services.uploads import read_upload

router = APIRouter(prefix="/v1", tags=["fit"])

# Form fields shared by the fitting endpoints (documented once).
SpectrumField = Annotated[Spectrum, Form(description="visible (RGB) or nir (one channel)")]
BboxField = Annotated[str | None, Form(description="vehicle box x,y,w,h in pixels (optional)")]
IntrinsicsField = Annotated[
    str | None, Form(description="fx,fy,cx,cy in pixels; default fx=fy=1.2*max(w,h), cx=(w-1)/2, cy=(h-1)/2")
]
ModelField = Annotated[str | None, Form(description="template id: skip model choice")]
ViewField = Annotated[
    str | None,
    Form(
        description="front, rear or side: the end of the vehicle the camera sees, when the caller knows it "
        "(a tunnel or gate camera); the pose search keeps only poses of that end"
    ),
]
PoseField = Annotated[
    str | None,
    Form(description="pose JSON {R, t} or {azimuth_deg, elevation_deg, distance_m}: skip pose search (needs model)"),
]


@router.post("/fit", response_model=FitResponse, responses=error_responses(400, 404, 413, 422))
def fit(
    services: ServicesDep,
    response: Response,
    image: Annotated[UploadFile, File(description="PNG, JPEG, WebP or BMP")],
    spectrum: SpectrumField = "visible",
    bbox: BboxField = None,
    intrinsics: IntrinsicsField = None,
    model: ModelField = None,
    pose: PoseField = None,
    view: ViewField = None,
):
    """Fit one image: template, pose, albedo and SH lighting (the contract's fit JSON) plus preview
    URLs (overlay, rerendered). ``bbox`` is the vehicle's box (without one the vehicle is located
    and every vehicle seen is listed in ``candidates``); ``model`` with ``pose`` skips the pose
    search and estimates only albedo and lighting."""
    with services.fit_gate.reserve():  # its place in line: served in arrival order
        upload = read_upload(image, services.settings.max_pixels, "image")
        prepared = prepare_upload(upload, FitOptions(spectrum, bbox, intrinsics, model, pose, view), services.settings)
        with services.fit_gate.slot():
            result, decoded = fit_prepared(prepared, services.settings)
            answer = {**fit_json(result), "previews": fit_previews(result, decoded, services.previews)}
    return queue_wait_header(response, services, answer)
