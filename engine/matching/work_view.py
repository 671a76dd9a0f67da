"""Where a fit looks: the caller's box checked (``parse_bbox``), the projected template's box
(``projected_box``) and the *work view* - that box plus an 8 % margin at native resolution up
to ``FIT_MAX_SIDE`` px, its G-buffers and harmonic basis area-downsampled together so the
image model stays exact. Worked number: a 800 x 300 px box grows by 64 px on each side to
928 x 428 px and is reduced by 400 / 928 = 0.431 to 400 x 184 px.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose, project
from engine.core.errors import InputError
from engine.core.mesh import Template
from engine.core.sh import sh_basis
from engine.render.renderer import RenderOutput, get_renderer

WORK_LONG_SIDE = 192  # the stored crop that matching compares at
FIT_MAX_SIDE = 400  # reflectance runs on the native crop up to this long side
CROP_MARGIN = 0.08
NEAR_M = 0.1
MAX_BBOX_COORD = 1e5  # images are at most 8192 px a side; anything far beyond is a mistake, not a box


def bbox_numbers(bbox) -> list[float]:
    """``"x,y,w,h"`` text or 4 numbers -> 4 finite floats within +-MAX_BBOX_COORD px; InputError
    with a sentence otherwise (``"1e308,0,1e308,10"``: "bbox numbers must lie within +-100000 pixels")."""
    if isinstance(bbox, str):
        try:
            vals = [float(v) for v in bbox.split(",")]
        except ValueError:
            raise InputError(f"bbox must be four numbers 'x,y,w,h', got {bbox!r}") from None
    else:
        try:
            vals = [float(v) for v in bbox]
        except (TypeError, ValueError):
            raise InputError("bbox must be four numbers x, y, w, h") from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise InputError("bbox must be four finite numbers x, y, w, h")
    if max(abs(v) for v in vals) > MAX_BBOX_COORD:
        raise InputError(f"bbox numbers must lie within +-{MAX_BBOX_COORD:g} pixels")
    return vals


def parse_bbox(bbox, width: int, height: int) -> tuple[int, int, int, int] | None:
    """``"x,y,w,h"`` text or 4 numbers (``bbox_numbers``) -> ints clipped to the image;
    InputError if empty."""
    if bbox is None:
        return None
    vals = bbox_numbers(bbox)
    x, y, w, h = vals
    if w <= 0 or h <= 0:
        raise InputError("bbox width and height must be positive")
    x0, y0 = max(0, int(round(x))), max(0, int(round(y)))
    x1, y1 = min(width, int(round(x + w))), min(height, int(round(y + h)))
    if x1 - x0 < 4 or y1 - y0 < 4:
        raise InputError(f"bbox {[round(v, 1) for v in vals]} lies outside the {width}x{height} image")
    return (x0, y0, x1 - x0, y1 - y0)


def projected_box(template: Template, pose: Pose, K: Intrinsics) -> tuple[int, int, int, int]:
    """The template's projected bounding box clipped to the image, as (x, y, w, h).

    InputError when the pose puts the vehicle behind the camera or outside the image.
    """
    uv, z = project(template.render.vertices, pose, K)
    if (z <= NEAR_M).all():
        raise InputError("the pose puts the vehicle behind the camera")
    if (z <= NEAR_M).any():
        raise InputError("the pose puts part of the vehicle behind the camera (closer than 0.1 m)")
    lo, hi = uv.min(0), uv.max(0)
    x0, y0 = max(0, int(math.floor(lo[0] + 0.5))), max(0, int(math.floor(lo[1] + 0.5)))
    x1, y1 = min(K.width, int(math.floor(hi[0] + 0.5)) + 1), min(K.height, int(math.floor(hi[1] + 0.5)) + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        raise InputError("the pose puts the vehicle outside the image (or leaves less than 8 pixels of it inside)")
    return (x0, y0, x1 - x0, y1 - y0)


def work_crop(
    image: np.ndarray, K: Intrinsics, box: tuple[int, int, int, int], long_side: int = WORK_LONG_SIDE
) -> tuple[np.ndarray, Intrinsics, tuple[int, int, int, int]]:
    """Crop ``box`` plus a margin and resize it so its long side is ``long_side`` px.

    Returns (crop (h, w, C) float32, its intrinsics, the crop box in the image). Pixel
    centres map as u' = (u - x0 + 0.5) * sx - 0.5 (sx = w' / w), as ``Intrinsics.scaled``.
    """
    x0, y0, cw, ch = crop_region(image.shape, box)
    x1, y1 = x0 + cw, y0 + ch
    s = long_side / max(cw, ch)
    nw, nh = max(8, int(round(cw * s))), max(8, int(round(ch * s)))
    sx, sy = nw / cw, nh / ch
    sub = image[y0:y1, x0:x1]
    interp = cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
    crop = cv2.resize(sub, (nw, nh), interpolation=interp)
    if crop.ndim == 2:
        crop = crop[..., None]
    Kc = Intrinsics(K.fx * sx, K.fy * sy, (K.cx - x0 + 0.5) * sx - 0.5, (K.cy - y0 + 0.5) * sy - 0.5, nw, nh)
    return np.ascontiguousarray(crop, dtype=np.float32), Kc, (x0, y0, cw, ch)


def crop_region(shape: tuple[int, int], box: tuple[int, int, int, int]) -> tuple[int, int, int, int]:
    """``box`` grown by the crop margin and clipped to an image of ``shape`` (H, W)."""
    H, W = shape[:2]
    x, y, w, h = box
    m = CROP_MARGIN * max(w, h)
    x0, y0 = max(0, int(math.floor(x - m))), max(0, int(math.floor(y - m)))
    x1, y1 = min(W, int(math.ceil(x + w + m))), min(H, int(math.ceil(y + h + m)))
    return x0, y0, x1 - x0, y1 - y0


@dataclass
class WorkView:
    """What the reflectance fits run on: an image crop, its camera and G-buffers.

    Up to ``FIT_MAX_SIDE`` the crop is native (pixels and G-buffers coincide exactly). Larger
    crops are area-downsampled, and so are the nine harmonic basis images of a native render
    (``basis``, (h*w, 9)): shading is linear in the basis, so a downsampled pixel stays exactly
    ``rho * basis @ l`` where one part covers it (``pure``), instead of the ~1 % bias of
    evaluating the harmonics at the centre normal of a blended pixel.
    """

    image: np.ndarray
    K: Intrinsics
    gbuf: RenderOutput
    basis: np.ndarray | None = None
    pure: np.ndarray | None = None


def work_view(
    image: np.ndarray,
    K: Intrinsics,
    template: Template,
    pose: Pose,
    box: tuple[int, int, int, int],
    max_side: int = FIT_MAX_SIDE,
) -> WorkView:
    """The fit's WorkView of ``template`` at ``pose`` around ``box`` (see WorkView)."""
    x0, y0, cw, ch = crop_region(image.shape, box)
    Kn = K.cropped(x0, y0, cw, ch)
    sub = np.ascontiguousarray(image[y0 : y0 + ch, x0 : x0 + cw])
    r = get_renderer()
    if max(cw, ch) <= max_side:
        return WorkView(sub, Kn, r.render(template.render, pose, Kn))
    s = max_side / max(cw, ch)
    nw, nh = max(8, int(round(cw * s))), max(8, int(round(ch * s)))
    sx, sy = nw / cw, nh / ch
    Kw = Intrinsics(Kn.fx * sx, Kn.fy * sy, (Kn.cx + 0.5) * sx - 0.5, (Kn.cy + 0.5) * sy - 0.5, nw, nh)
    gn = r.render(template.render, pose, Kn)

    def down(a):
        a = np.asarray(a, dtype=np.float32)
        a = a if a.ndim == 3 else a[..., None]
        # cv2's area resize takes at most 4 channels at a time.
        chunks = [
            cv2.resize(np.ascontiguousarray(a[..., i : i + 4]), (nw, nh), interpolation=cv2.INTER_AREA)
            for i in range(0, a.shape[2], 4)
        ]
        return np.concatenate([c if c.ndim == 3 else c[..., None] for c in chunks], axis=2)

    Y = sh_basis(gn.normals).astype(np.float32) * gn.mask[..., None]
    parts = np.stack([gn.part == p for p in range(4)], axis=-1)
    pure = down(parts).max(axis=-1) >= 0.999
    return WorkView(down(sub), Kw, r.render(template.render, pose, Kw), down(Y).reshape(-1, 9).astype(np.float64), pure)
