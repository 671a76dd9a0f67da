"""Enrolled images: ``/v1/images/{id}`` read/delete, its thumbnail and original bytes."""

from fastapi import APIRouter, Response

from app.api.deps import ApiKeyDep, ServicesDep, SessionDep
from app.schemas import ImageOut, error_responses
from app.services import galleries

router = APIRouter(prefix="/v1/images", tags=["images"])

_PNG = {200: {"content": {"image/png": {}}, "description": "a PNG"}}


@router.get("/{image_id}", response_model=ImageOut, responses=error_responses(404))
def get_image(image_id: str, session: SessionDep):
    """One enrolled image: its gallery, fit, file name, size and thumbnail URL."""
    return galleries.image_record(galleries.get_image(session, image_id))


@router.delete("/{image_id}", status_code=204, response_class=Response, dependencies=[ApiKeyDep],
               responses=error_responses(401, 404))
def delete_image(image_id: str, session: SessionDep, services: ServicesDep):
    """Remove one image from its gallery; 204."""
    galleries.delete_image(session, image_id, services.fit_cache)
    return Response(status_code=204)


@router.get("/{image_id}/thumbnail.png", response_class=Response, responses={**_PNG, **error_responses(404)})
def thumbnail(image_id: str, session: SessionDep):
    """The image's stored thumbnail (PNG)."""
    img = galleries.get_image(session, image_id, with_bytes="thumbnail")
    return Response(img.thumbnail, media_type="image/png", headers={"Cache-Control": "private, max-age=86400"})


@router.get("/{image_id}/original", response_class=Response,
            responses={200: {"content": {"image/*": {}}, "description": "the uploaded bytes"},
                       **error_responses(404)})
def original(image_id: str, session: SessionDep):
    """The image's bytes as uploaded."""
    img = galleries.get_image(session, image_id, with_bytes="original")
    return Response(img.original, media_type=img.media_type)
