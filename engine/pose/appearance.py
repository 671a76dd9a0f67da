"""Appearance consistency of a pose: a cue beyond edges against front/rear and mirror flips.

Edges alone confuse azimuth ``a`` with ``a + 180``, ``180 - a`` and ``-a`` (a box-like
outline looks much the same from the front and the back). The image's shading does not:
under the contract's Lambertian model the body pixels are ``albedo * sum_k c_k Y_k(n)``, one
albedo times a smooth 9-coefficient SH function of the normal, while the windows are dark.
With the wrong flip, body normals fall on windows, wheels and background, and no single
albedo x SH fits them.

``appearance_residual`` renders the template's part labels and normals at the pose (its
low-poly search mesh: 1,680 triangles render in 1.3 ms at 200 px against 5.7 ms for the
~20,000 of the render mesh, and the choice judges about ten poses a fit), fits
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

__all__ = ["appearance_residual", "appearance_terms", "end_zones", "shading_factor"]

MAX_SIDE = 200  # px: the image is judged at most this large (shading is smooth)
MIN_BODY_PX = 40
KEEP_FRACTION = 0.75  # the residual is judged on the best-fitting 75 % of the body pixels
RESIDUAL_WEIGHT = 0.5  # shading_factor = 1 + RESIDUAL_WEIGHT * min(residual, 1) ...
WINDOW_WEIGHT = 0.25  # ... + WINDOW_WEIGHT * min(window ratio, 2)


def _sh_solve(B: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Least-squares SH coefficients by the 9 x 9 normal equations (``np.linalg.lstsq``'s SVD
    of the (N, 9) basis took 28 ms a call on two busy cores, 0.7 s of a 1.9 s fit over its ~9
    candidates; this takes < 1 ms). The SH basis columns are well conditioned on a body's
    normals; the small ridge only keeps a degenerate (flat, one-normal) body solvable - in
    float64: the float32 basis of a rank-deficient body (a low-poly mesh showing a few flat
    faces) lost a 1e-9 ridge to rounding and left an exactly singular matrix."""
    B = np.asarray(B, np.float64)
    A = B.T @ B
    ridge = 1e-9 * max(float(np.trace(A)), 1e-12)
    try:
        return np.linalg.solve(A + ridge * np.eye(A.shape[0]), B.T @ np.asarray(v, np.float64))
    except np.linalg.LinAlgError:  # not finite (a NaN normal): the SVD copes
        return np.linalg.lstsq(B, v, rcond=None)[0]


def appearance_residual(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> tuple[float, float]:
    """(relative SH-fit residual on the body, window/body grey ratio) of ``template`` in
    ``pose`` over ``image`` (engine float (H, W, C)); (inf, inf) when too little body shows."""
    return appearance_terms(image, template, pose, K)[:2]


# Front/rear lamp evidence. Edges and shading confuse azimuth a with a + 180 on a box-like
# car; its lamps do not: tail lamps are red, head lamps white or amber. The *end zones* are
# the search mesh's faces within END_ZONE_M of the front / rear end (bumper, lamps, the ends
# of hood and boot: a real car's lamps sit somewhere in there, seldom where our light
# patches are). Per zone in sight (at least MIN_ZONE_PX pixels) its redness - (R - max(G, B))
# / (R + 0.05) on the sRGB image, the saturation of a red hue, dark red as much as bright -
# at the LAMP_QUANTILE (lamps are a small part of a zone: 0.9 missed the lamps of most rear
# views) minus the body's upper-quartile redness (a paint highlight is no lamp; not the lamp
# quantile of the body, which a close rear view's lamps set themselves), both clamped at 0.
# The term is front zone - rear zone: a pose that puts its front where tail lamps are is
# penalised, one that puts its rear there is favoured; clipped to +-LAMP_CLIP, weighted by
# LAMP_WEIGHT in ``shading_factor``. On red, orange or yellow paint (body upper-quartile
# redness above RED_BODY) tail lamps do not stand out: no term. Measured at the true pose
# and its a + 180 turn (true template, 40 apollo-dev/pose + 40 cycles-dev images): lower at
# the truth for 37, higher for 10 (most by under 0.03), equal (no lamp in sight) for 33; with
# the 0.9 quantile and the body's lamp-quantile reference 19, 12 and 49. Rear views at the
# truth: -0.15 to -0.30.
END_ZONE_M = 0.35
LAMP_QUANTILE = 0.95
MIN_ZONE_PX = 12
LAMP_CLIP = 0.3
RED_BODY = 0.2  # body upper-quartile redness above this (red / orange / yellow paint): no lamp term
LAMP_WEIGHT = 0.5
_zones: dict[str, np.ndarray] = {}


def end_zones(mesh) -> np.ndarray:
    """Per face of ``mesh``: +1 front end zone, -1 rear end zone, 0 neither (cached by key)."""
    z = _zones.get(mesh.key)
    if z is None:
        x = mesh.vertices[mesh.faces].mean(1)[:, 0]
        lo, hi = mesh.vertices[:, 0].min(), mesh.vertices[:, 0].max()
        z = np.where(x > hi - END_ZONE_M, 1, np.where(x < lo + END_ZONE_M, -1, 0)).astype(np.int8)
        if len(_zones) > 64:
            _zones.clear()
        _zones[mesh.key] = z
    return z


def _lamp_term(img: np.ndarray, g, body: np.ndarray, mesh) -> float:
    """Front minus rear end-zone redness of the render ``g`` over ``img`` (see END_ZONE_M)."""
    if img.ndim != 3 or img.shape[2] != 3:
        return 0.0
    red = (img[..., 0] - np.maximum(img[..., 1], img[..., 2])) / (img[..., 0] + 0.05)
    q_paint = float(np.quantile(red[body], 0.75))
    if q_paint > RED_BODY:
        return 0.0  # red, orange or yellow paint: tail lamps do not stand out from it
    # The paint's reference is its upper quartile, not the lamp quantile: in a close rear view
    # the red lamps cover more than a tenth of the body's pixels and set that quantile
    # themselves (the vehicle-rear frames' lamp term was 0 at the true rear pose). Quantiles
    # clamped at 0: a blue body is not "less red" than a grey lamp or window.
    ref = max(float(q_paint), 0.0)
    zone = np.zeros(g.tri.shape, np.int8)
    hit = g.tri >= 0
    zone[hit] = end_zones(mesh)[g.tri[hit]]
    out = 0.0
    for sgn in (1, -1):
        m = zone == sgn
        if m.sum() >= MIN_ZONE_PX:
            out += sgn * (max(float(np.quantile(red[m], LAMP_QUANTILE)), 0.0) - ref)
    return float(np.clip(out, -LAMP_CLIP, LAMP_CLIP))


def appearance_terms(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> tuple[float, float, float]:
    """``appearance_residual``'s two terms plus the front/rear lamp term (see END_ZONE_M)."""
    from engine.render.renderer import get_renderer

    H, W = image.shape[:2]
    s = min(1.0, MAX_SIDE / max(H, W))
    Kv = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    img = np.asarray(image, np.float32)
    if s < 1.0:
        Kv = Kv.scaled(s)
        img = cv2.resize(np.ascontiguousarray(img), (Kv.width, Kv.height), interpolation=cv2.INTER_AREA)
    grey = img if img.ndim == 2 else img.reshape(img.shape[0], img.shape[1], -1).mean(-1)
    g = get_renderer().render(template.search, pose, Kv)
    # Erode the masks: pixels on a part's border mix two materials.
    ker = np.ones((3, 3), np.uint8)
    body = cv2.erode((g.part == PART_BODY).astype(np.uint8), ker) > 0
    win = cv2.erode((g.part == PART_WINDOW).astype(np.uint8), ker) > 0
    if body.sum() < MIN_BODY_PX:
        return float("inf"), float("inf"), 0.0
    v = grey[body].astype(np.float64)
    B = sh_basis(g.normals[body])
    coef = _sh_solve(B, v)
    # Trimmed: refit on the best-fitting KEEP_FRACTION and judge by those pixels only, so a
    # second paint (a black roof) or a highlight does not condemn the true view.
    r = np.abs(B @ coef - v)
    keep = r <= np.quantile(r, KEEP_FRACTION)
    coef = _sh_solve(B[keep], v[keep])
    r = np.sort(np.abs(B @ coef - v))[: max(1, int(KEEP_FRACTION * len(v)))]
    res = float(np.sqrt(np.mean(r**2)) / max(v.mean(), 1e-3))
    ratio = float(grey[win].mean() / max(v.mean(), 1e-3)) if win.sum() >= 10 else 1.0
    lamp = _lamp_term(img, g, body, template.search)
    return res, ratio, lamp


def shading_factor(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> float:
    """``1 + RESIDUAL_WEIGHT * min(residual, 1) + WINDOW_WEIGHT * min(window ratio, 2)
    + LAMP_WEIGHT * lamp term``, in [0.85, 2.15] (lower = more consistent): what ``engine.pose.choice``
    multiplies an edge distance
    by. The caps keep a view with nothing to judge (too little body in sight: inf, no lamp
    term) at the worst factor, 2, rather than infinite (an infinite model score is not even
    JSON). Worked number: residual 0.10, ratio 0.3 and lamp term -0.2 (red at its rear) give
    1 + 0.05 + 0.075 - 0.1 = 1.025."""
    res, ratio, lamp = appearance_terms(image, template, pose, K)
    return float(1.0 + RESIDUAL_WEIGHT * min(res, 1.0) + WINDOW_WEIGHT * min(ratio, 2.0) + LAMP_WEIGHT * lamp)
