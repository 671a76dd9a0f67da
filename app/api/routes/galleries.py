"""Galleries: ``/v1/galleries`` create/list/read/delete, and enrollment of images into one.

Enrolling one image answers 201 with its fit; several images answer 202 with a job to poll
at ``/v1/jobs/{id}`` (each image is committed on its own once its fit succeeded).
"""

from typing import Annotated

from fastapi import APIRouter, File, Form, Response, UploadFile, status
from fastapi.responses import JSONResponse

from app.api.deps import ApiKeyDep, ServicesDep, SessionDep
from app.api.routes.fit import ViewField
from app.schemas import EnrollResponse, GalleryCreate, GalleryOut, ImageOut, JobAccepted, Spectrum, error_responses
from app.services import enrollment, galleries
from app.services.uploads import read_some_uploads

router = APIRouter(prefix="/v1/galleries", tags=["galleries"])


@router.post(
    "", status_code=201, response_model=GalleryOut, dependencies=[ApiKeyDep], responses=error_responses(401, 409)
)
def create_gallery(body: GalleryCreate, session: SessionDep):
    """Create an empty gallery of one spectrum (201); a name already taken answers 409."""
    return galleries.create_gallery(session, body.name, body.spectrum)


@router.get("", response_model=list[GalleryOut])
def list_galleries(session: SessionDep):
    """Every gallery, with its spectrum and image count."""
    return galleries.list_galleries(session)


@router.get("/{gallery_id}", response_model=GalleryOut, responses=error_responses(404))
def get_gallery(gallery_id: str, session: SessionDep):
    """One gallery by id."""
    return galleries.gallery_out(session, gallery_id)


@router.delete(
    "/{gallery_id}",
    status_code=204,
    response_class=Response,
    dependencies=[ApiKeyDep],
    responses=error_responses(401, 404),
)
def delete_gallery(gallery_id: str, session: SessionDep, services: ServicesDep):
    """Delete a gallery with its images (a running enrolment job of it ends); 204."""
    galleries.delete_gallery(session, gallery_id, services.fit_cache)
    return Response(status_code=204)


@router.get("/{gallery_id}/images", response_model=list[ImageOut], responses=error_responses(404))
def list_images(gallery_id: str, session: SessionDep):
    """The images enrolled in a gallery, each with its fit."""
    return galleries.list_images(session, gallery_id)


@router.post(
    "/{gallery_id}/images",
    status_code=201,
    dependencies=[ApiKeyDep],
    response_model=EnrollResponse,
    responses={
        202: {"model": JobAccepted, "description": "several images: an enrollment job"},
        **error_responses(400, 401, 404, 413, 422),
    },
)
def enroll_images(
    gallery_id: str,
    session: SessionDep,
    services: ServicesDep,
    image: Annotated[list[UploadFile], File(description="one or more images (PNG, JPEG, WebP, BMP)")],
    bbox: Annotated[
        list[str] | None, Form(description="x,y,w,h in pixels: one for all images, or one per image in order")
    ] = None,
    spectrum: Annotated[Spectrum | None, Form(description="must equal the gallery's spectrum")] = None,
    intrinsics: Annotated[str | None, Form(description="fx,fy,cx,cy in pixels")] = None,
    model: Annotated[str | None, Form(description="template id: skip model choice")] = None,
    pose: Annotated[
        str | None, Form(description="pose JSON {R, t} or {azimuth_deg, ...}: skip pose search (needs model)")
    ] = None,
    view: ViewField = None,
):
    """Enrol one or more images into a gallery. One image is fitted now (201: its id and fit);
    several run as an enrolment job (202 with the job id: poll ``GET /v1/jobs/{job_id}``).
    ``bbox`` is one box for every image or one per image in order; ``spectrum``, when given,
    must be the gallery's. In a mixed batch the unreadable images are listed in ``refused``
    (index, filename, reason) and the others enrolled; when none is readable the answer is 400."""
    gallery = galleries.get_gallery(session, gallery_id)
    session.close()  # no transaction stays open during the fit (enrollment uses its own sessions)
    # A mixed batch enrols the readable images and lists the refused ones (all unreadable: 400).
    uploads, kept, refused = read_some_uploads(
        image, services.settings, label="image", max_count=services.settings.max_images_per_request
    )
    if bbox and len(bbox) == len(image) > 1 and refused:
        bbox = [bbox[i] for i in kept]  # one box per image: the kept images keep theirs
    opts = enrollment.EnrollOptions.build(
        gallery, uploads, bboxes=bbox, spectrum=spectrum, intrinsics=intrinsics, model=model, pose=pose, view=view
    )
    if len(uploads) == 1:
        record = enrollment.enroll_one(services, gallery.id, uploads[0], opts.per_image[0])
        return {"images": [record], "refused": refused}
    job_id = enrollment.start_job(services, gallery.id, uploads, opts)
    return JSONResponse(
        {"job": job_id, "refused": refused},
        status_code=status.HTTP_202_ACCEPTED,
        headers={"Location": f"/v1/jobs/{job_id}"},
    )
