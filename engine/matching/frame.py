"""Fits of a reduced copy of a large image, told in the original image's pixels.

A 40 MP photo decoded whole is 480 MB of float32 before the fit renders anything at its size;
the service decodes such an image reduced (``engine.core.imageio.decode_image(reduce=...)``)
to a long side of ``fit_max_side`` px and fits that. The caller's box and intrinsics go into the
reduced frame (``box_into``, ``intrinsics_into``) and the fit comes back out of it
(``fit_out_of``): every image-pixel quantity maps by the resize factor ``s`` (reduced = s x
original): box corners and sizes divide by s, intrinsics are ``Intrinsics.scaled(1 / s)`` at the
original width and height; poses, albedo, lighting and the texel maps are the same in both
frames (the crops keep their own cameras). Worked number: a 7300 x 5475 photo fitted at
1600 x 1200 (s = 0.21918): a reduced box [674, 440, 675, 325] is [3075, 2007, 3080, 1483] in
the photo, and the reduced default fx = 1.2 x 1600 = 1920 is 8760 = 1.2 x 7300.
"""

from __future__ import annotations

from dataclasses import replace

from engine.core.camera import Intrinsics
from engine.core.errors import InputError

from .fit import Fit
from .work_view import bbox_numbers


def reduced_size(width: int, height: int, max_side: int, min_side: int = 32) -> tuple[float, int, int]:
    """(s, width', height') of the reduced frame: long side ``max_side`` (s = 1 when the image is
    no longer), the short side kept at least ``min_side``. 7300 x 5475 at 1600 -> (0.21918, 1600, 1200)."""
    long_side = max(width, height)
    if long_side <= max_side:
        return 1.0, width, height
    s = max(max_side / long_side, min(1.0, min_side / min(width, height)))
    return s, max(1, round(width * s)), max(1, round(height * s))


def box_into(bbox, s: float):
    """The caller's box (``"x,y,w,h"`` text or 4 numbers, ``bbox_numbers``) in the reduced frame;
    None stays None."""
    if bbox is None or s == 1.0:
        return bbox
    return [v * s for v in bbox_numbers(bbox)]


def intrinsics_into(intrinsics, s: float, width: int, height: int):
    """The caller's intrinsics (``"fx,fy,cx,cy"`` text, an Intrinsics or None) in the reduced frame."""
    if intrinsics is None or s == 1.0:
        return intrinsics
    if isinstance(intrinsics, str):
        intrinsics = Intrinsics.parse(intrinsics, width, height)
    if not isinstance(intrinsics, Intrinsics):
        raise InputError("intrinsics must be 'fx,fy,cx,cy' or an Intrinsics")
    return intrinsics.scaled(s)


def _box(box, k: float, as_int: bool):
    vals = [v * k for v in box]
    return tuple(int(round(v)) for v in vals) if as_int else [float(v) for v in vals]


def rescaled(fit: Fit, k: float, width: int, height: int) -> Fit:
    """``fit`` told in the pixels of its image resized by ``k`` to ``width`` x ``height`` (the
    same object when k == 1): boxes times k, intrinsics ``scaled(k)`` at exactly that size.
    Template views map alike; nothing else changes (the crops keep their own cameras)."""
    if k == 1.0:
        return fit
    K = fit.intrinsics.scaled(k)
    K = Intrinsics(K.fx, K.fy, K.cx, K.cy, int(width), int(height))
    candidates = [{**c, "bbox": _box(c["bbox"], k, False)} if "bbox" in c else dict(c) for c in fit.candidates]
    views = {t: rescaled(v, k, width, height) for t, v in fit.template_views.items()}
    out = replace(
        fit,
        intrinsics=K,
        bbox=_box(fit.bbox, k, True),
        crop_box=_box(fit.crop_box, k, True),
        candidates=candidates,
        template_views=views,
        _cache={},
        search_box=None if fit.search_box is None else tuple(_box(fit.search_box, k, False)),
    )
    if "gbuf" in fit._cache:  # the crop's render does not depend on the frame
        out._cache["gbuf"] = fit._cache["gbuf"]
    return out


def fit_out_of(fit: Fit, s: float, width: int, height: int) -> Fit:
    """``fit``, made on the image reduced by ``s``, in the pixels of the ``width`` x ``height``
    original (``rescaled`` by 1 / s)."""
    return fit if s == 1.0 else rescaled(fit, 1.0 / s, width, height)
