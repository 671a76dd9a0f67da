"""Appearance consistency of a pose: a cue beyond edges against front/rear and mirror flips.

Edges alone confuse azimuth ``a`` with ``a + 180``, ``180 - a`` and ``-a`` (a box-like
outline looks much the same from the front and the back). The image's shading does not:
under the contract's Lambertian model the body pixels are ``albedo * sum_k c_k Y_k(n)``, one
albedo times a smooth 9-coefficient SH function of the normal, while the windows are dark.
With the wrong flip, body normals fall on windows, wheels and background, and no single
albedo x SH fits them.

``appearance_residual`` renders the template's part labels and normals at the pose, fits
the 9 SH coefficients (the albedo folds into them) to the grey body pixels by least squares
(trimmed: refitted on the best-fitting ``KEEP_FRACTION`` of them, so a two-tone roof or a
highlight is outliers, not misfit) and returns the RMS residual of those pixels divided by
the mean body grey level, plus the window/body grey ratio (windows should be darker). Worked
number: kept body pixels 0.05 RMS off the fit over a mean grey of 0.5 give a residual
0.05 / 0.5 = 0.10; windows at 0.1 over such a body give a ratio 0.2. The frame is judged
at most ``MAX_SIDE`` px across, so a vehicle a few tens of pixels wide in a large photo
shows too little body to judge (inf; ``shading_factor`` then gives every view the same
worst factor and the edges decide: judged at its own pixels instead, such a car's
shading misled the choice on KITTI, 2 of 3 azimuths within 20 deg became 1 of 3).
"""

from __future__ import annotations

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import PART_BODY, PART_WINDOW, Template
from engine.core.sh import sh_basis

__all__ = ["appearance_residual", "shading_factor"]

MAX_SIDE = 200  # px: the image is judged at most this large (shading is smooth)
MIN_BODY_PX = 40
KEEP_FRACTION = 0.75  # the residual is judged on the best-fitting 75 % of the body pixels
RESIDUAL_WEIGHT = 0.5  # shading_factor = 1 + RESIDUAL_WEIGHT * min(residual, 1) ...
WINDOW_WEIGHT = 0.25  # ... + WINDOW_WEIGHT * min(window ratio, 2)


def appearance_residual(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> tuple[float, float]:
    """(relative SH-fit residual on the body, window/body grey ratio) of ``template`` in
    ``pose`` over ``image`` (engine float (H, W, C)); (inf, inf) when too little body shows."""
    from engine.render.renderer import get_renderer

    H, W = image.shape[:2]
    s = min(1.0, MAX_SIDE / max(H, W))
    Kv = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    img = np.asarray(image, np.float32)
    if s < 1.0:
        Kv = Kv.scaled(s)
        img = cv2.resize(np.ascontiguousarray(img), (Kv.width, Kv.height), interpolation=cv2.INTER_AREA)
    grey = img if img.ndim == 2 else img.reshape(img.shape[0], img.shape[1], -1).mean(-1)
    g = get_renderer().render(template.render, pose, Kv)
    # Erode the masks: pixels on a part's border mix two materials.
    ker = np.ones((3, 3), np.uint8)
    body = cv2.erode((g.part == PART_BODY).astype(np.uint8), ker) > 0
    win = cv2.erode((g.part == PART_WINDOW).astype(np.uint8), ker) > 0
    if body.sum() < MIN_BODY_PX:
        return float("inf"), float("inf")
    v = grey[body].astype(np.float64)
    B = sh_basis(g.normals[body])
    coef, *_ = np.linalg.lstsq(B, v, rcond=None)
    # Trimmed: refit on the best-fitting KEEP_FRACTION and judge by those pixels only, so a
    # second paint (a black roof) or a highlight does not condemn the true view.
    r = np.abs(B @ coef - v)
    keep = r <= np.quantile(r, KEEP_FRACTION)
    coef, *_ = np.linalg.lstsq(B[keep], v[keep], rcond=None)
    r = np.sort(np.abs(B @ coef - v))[: max(1, int(KEEP_FRACTION * len(v)))]
    res = float(np.sqrt(np.mean(r ** 2)) / max(v.mean(), 1e-3))
    ratio = float(grey[win].mean() / max(v.mean(), 1e-3)) if win.sum() >= 10 else 1.0
    return res, ratio


def shading_factor(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> float:
    """``1 + RESIDUAL_WEIGHT * min(residual, 1) + WINDOW_WEIGHT * min(window ratio, 2)``, in
    [1, 2] (lower = more consistent): what ``engine.pose.search`` multiplies an edge distance
    by. The caps keep a view with nothing to judge (too little body in sight: inf) at the
    worst factor, 2, rather than infinite (an infinite model score is not even JSON). Worked number: residual 0.10 and ratio 0.3 give
    1 + 0.05 + 0.075 = 1.125."""
    res, ratio = appearance_residual(image, template, pose, K)
    return float(1.0 + RESIDUAL_WEIGHT * min(res, 1.0) + WINDOW_WEIGHT * min(ratio, 2.0))
