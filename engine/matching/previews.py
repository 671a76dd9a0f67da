"""Preview images of a fit (overlay, re-rendered template, albedo map) and the display fill of
unseen texels; all float RGB (H, W, 3) in [0, 1] at the image's resolution.
"""

from __future__ import annotations

import numpy as np

from engine.core.mesh import PART_BODY
from engine.core.sh import shading
from engine.render.renderer import get_renderer

from .fit import Fit


def _rgb(image: np.ndarray) -> np.ndarray:
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 2:
        a = a[..., None]
    return np.repeat(a, 3, axis=2) if a.shape[2] == 1 else a[..., :3].copy()


def filled_texels(fit: Fit) -> np.ndarray:
    """The albedo map with unseen texels filled for display only: body texels get the uniform
    albedo, other parts the median of their part's seen texels (grey 0.1 if none)."""
    vals = fit.albedo_map.astype(np.float32).copy()
    parts = fit.template.render.face_parts
    unseen = ~np.isfinite(vals).all(1)
    for p in np.unique(parts):
        sel = parts == p
        if p == PART_BODY:
            fill = fit.albedo
        else:
            seen = sel & ~unseen
            fill = np.median(vals[seen], axis=0) if seen.any() else np.full(fit.channels, 0.1)
        vals[sel & unseen] = fill
    return vals


def preview_overlay(fit: Fit, image: np.ndarray) -> np.ndarray:
    """Template edges (renderer ``edges``) drawn in green over the image, full resolution."""
    g = get_renderer().render(fit.template.render, fit.pose, fit.intrinsics)
    out = _rgb(image)
    out[g.edges] = (0.1, 1.0, 0.2)
    return out


def preview_rerendered(fit: Fit, image: np.ndarray) -> np.ndarray:
    """The template drawn with the fitted albedo map and SH in the fitted pose over the image."""
    g = get_renderer().render(fit.template.render, fit.pose, fit.intrinsics)
    out = _rgb(image)
    m = g.mask
    vals = filled_texels(fit)[g.tri[m]] * shading(g.normals[m], fit.sh)
    out[m] = _rgb(np.clip(vals, 0, 1)[None])[0]
    return out


def checker(H: int, W: int, cell: int = 8) -> np.ndarray:
    """Neutral grey checkerboard (H, W, 3) marking unseen texels."""
    yy, xx = np.mgrid[0:H, 0:W]
    c = np.where(((yy // cell) + (xx // cell)) % 2 == 0, 0.45, 0.6).astype(np.float32)
    return np.repeat(c[..., None], 3, axis=2)


def preview_albedo(fit: Fit, image: np.ndarray) -> np.ndarray:
    """The albedo map drawn unshaded in the fitted pose (unseen texels as a grey checker) over
    the image dimmed to half."""
    g = get_renderer().render(fit.template.render, fit.pose, fit.intrinsics)
    out = 0.5 * _rgb(image)
    m = g.mask
    vals = fit.albedo_map[g.tri[m]]
    known = np.isfinite(vals).all(1)
    chk = checker(*g.mask.shape)[m]
    col = _rgb(np.clip(np.nan_to_num(vals), 0, 1)[None])[0]
    out[m] = np.where(known[:, None], col, chk)
    return out
