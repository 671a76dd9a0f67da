"""Enrolled images: ``/v1/images/{id}`` read/delete, its thumbnail, original bytes and the
fitted template's overlay."""

import dataclasses

import cv2
from fastapi import APIRouter, Response
from sqlalchemy import select

from app.api.deps import ApiKeyDep, ServicesDep, SessionDep
from app.db.models import Image
from app.schemas import ImageOut, error_responses
from app.services import galleries
from app.services.uploads import check_upload
from engine.core.errors import NotFoundError
from engine.core.imageio import encode_png
from engine.matching.fit import Fit
from engine.matching.previews import preview_overlay

router = APIRouter(prefix="/v1/images", tags=["images"])

OVERLAY_LONG_SIDE = 480  # a card's picture, not a full preview
_PNG = {200: {"content": {"image/png": {}}, "description": "a PNG"}}


@router.get("/{image_id}", response_model=ImageOut, responses=error_responses(404))
def get_image(image_id: str, session: SessionDep):
    """One enrolled image: its gallery, fit, file name, size and thumbnail URL."""
    return galleries.image_record(galleries.get_image(session, image_id))


@router.delete(
    "/{image_id}",
    status_code=204,
    response_class=Response,
    dependencies=[ApiKeyDep],
    responses=error_responses(401, 404),
)
def delete_image(image_id: str, session: SessionDep, services: ServicesDep):
    """Remove one image from its gallery; 204."""
    galleries.delete_image(session, image_id, services.fit_cache)
    return Response(status_code=204)


@router.get("/{image_id}/thumbnail.png", response_class=Response, responses={**_PNG, **error_responses(404)})
def thumbnail(image_id: str, session: SessionDep):
    """The image's stored thumbnail (PNG)."""
    img = galleries.get_image(session, image_id, with_bytes="thumbnail")
    return Response(img.thumbnail, media_type="image/png", headers={"Cache-Control": "private, max-age=86400"})


@router.get(
    "/{image_id}/original",
    response_class=Response,
    responses={200: {"content": {"image/*": {}}, "description": "the uploaded bytes"}, **error_responses(404)},
)
def original(image_id: str, session: SessionDep):
    """The image's bytes as uploaded."""
    img = galleries.get_image(session, image_id, with_bytes="original")
    return Response(img.original, media_type=img.media_type)


@router.get("/{image_id}/overlay.png", response_class=Response, responses={**_PNG, **error_responses(404)})
def overlay(image_id: str, session: SessionDep, services: ServicesDep):
    """The enrolled image with its fitted template's edges drawn in green (PNG, long side at
    most 480 px): how the fit understood it. 404 for an image stored without its full fit."""
    img = galleries.get_image(session, image_id, with_bytes="original")
    blob = session.scalar(select(Image.fit_blob).where(Image.id == image_id))
    if not blob:
        raise NotFoundError(f"image {image_id!r} was stored without its full fit: no overlay")
    fit = Fit.loads(blob)
    upload = check_upload(img.original, img.filename, services.settings.max_pixels)
    image, _ = upload.decode_for_fit(img.spectrum, services.settings.fit_max_side)
    s = min(1.0, OVERLAY_LONG_SIDE / max(fit.intrinsics.width, fit.intrinsics.height))
    K = fit.intrinsics.scaled(s)  # the image may be a reduced decode of the fit's frame
    small = cv2.resize(image, (K.width, K.height), interpolation=cv2.INTER_AREA)
    small = small[..., None] if small.ndim == 2 else small
    png = encode_png(preview_overlay(dataclasses.replace(fit, intrinsics=K, _cache={}), small))
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=86400"})
