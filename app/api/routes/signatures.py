"""``POST /v1/signatures``: the four projection-profile signatures of one vehicle crop."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, File, Form, UploadFile
from pydantic import BaseModel, Field

from app.services.uploads import sniff_image
from engine.core.errors import InputError
from engine.core.imageio import decode_image
from engine.handover.signatures import MIN_CROP_SIDE, compute_signatures, signatures_dict, to_grey

router = APIRouter(prefix="/v1", tags=["handover"])

MAX_CROP_BYTES = 20_000_000
# A vehicle crop is a few hundred pixels a side; 4 MP (2000 x 2000) leaves room for any real one
# and bounds the memory a signature costs (16 MB of float grey).
MAX_CROP_PIXELS = 4_000_000


class SignaturesOut(BaseModel):
    """Mean intensities in [0, 1] along rows, columns and both diagonals, resampled to ``length``."""

    vertical: list[float] = Field(..., description="row means, top to bottom")
    horizontal: list[float] = Field(..., description="column means, left to right")
    diagonal: list[float] = Field(
        ..., description="means along lines parallel to the main diagonal, top-right corner first"
    )
    antidiagonal: list[float] = Field(
        ..., description="means along lines parallel to the anti-diagonal, top-left corner first"
    )


def decode_crop(data: bytes, name: str = "image"):
    """Encoded bytes -> grey float32 crop; InputError (-> 400) when unreadable or under 8 px."""
    if len(data) > MAX_CROP_BYTES:
        raise InputError(f"{name} is larger than {MAX_CROP_BYTES // 1_000_000} MB")
    info = sniff_image(data, name)  # the size from the header, before any pixel is decoded
    if info.pixels > MAX_CROP_PIXELS:
        raise InputError(
            f"{name} is {info.width}x{info.height} pixels; a vehicle crop may hold at most "
            f"{MAX_CROP_PIXELS / 1e6:g} MP (crop the vehicle first)"
        )
    return to_grey(decode_image(data, "nir", name=name, min_side=MIN_CROP_SIDE))


@router.post(
    "/signatures",
    response_model=SignaturesOut,
    responses={400: {"description": "unreadable image, crop under 8 px, bad length"}},
)
def signatures(
    image: Annotated[UploadFile, File(description="vehicle crop (PNG, JPEG, ...); colour is turned to grey")],
    length: Annotated[int, Form(description="samples per signature (16-4096)")] = 150,
    interpolation: Annotated[str, Form(description="'nearest' (the paper) or 'linear'")] = "nearest",
):
    """The four projection-profile signatures (vertical, horizontal, diagonal, antidiagonal) of
    a vehicle crop, as ``vmatch signature``."""
    crop = decode_crop(image.file.read(), "image")
    return signatures_dict(compute_signatures(crop, length, interpolation))
