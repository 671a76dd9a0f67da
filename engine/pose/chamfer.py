"""Average closest-point distance (Hou et al. Eq. 1.1) and its robust variant, plus an overlay.

Eq. 1.1 (model -> image): with M the projected model edge points and D the image's edge
distance transform, ``d = (1 / |M|) * sum_{m in M} D(m)`` in pixels. The robust variant used
for every decision:

* model -> image distances are truncated at ``tau`` and read from the *oriented* distance
  transform (only image edges of a similar orientation explain a model edge), so one
  model point that lands in a blank region costs at most ``tau``;
* image -> model: the image edge pixels inside the projected model's box (grown by
  ``grow``) each take the (truncated) distance to the nearest model edge point, so a pose
  that leaves the vehicle's own edges unexplained cannot win by sitting on clutter;
* ``robust = 0.7 m2i + 0.3 i2m``: the model's own edges must be found (m2i), while image
  edges the template has no counterpart for (a real car's trim, a toy's big wheel rims)
  weigh less - an even split let such details pull the pose of shapes not ours.

Worked number: model points at distances (0, 1, 2, 30) px from the nearest image edge give
Eq. 1.1 = 8.25 px and, with tau = 10, a truncated mean of (0 + 1 + 2 + 10) / 4 = 3.25 px.
Points that project outside the image count as ``tau`` (plain: as the image diagonal).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose

from .edges import EdgeMap, distance_transform

DEFAULT_TAU = 10.0
M2I_WEIGHT = 0.7  # robust = M2I_WEIGHT * m2i + (1 - M2I_WEIGHT) * i2m


@dataclass
class ChamferScore:
    """Both distances of one pose, in pixels of the image they were measured on."""

    plain: float  # Eq. 1.1, model -> image, untruncated
    m2i: float  # truncated, oriented model -> image
    i2m: float  # truncated image -> model inside the projected box
    n_model: int
    n_image: int

    @property
    def robust(self) -> float:
        """The robust distance: ``M2I_WEIGHT`` m2i plus the rest i2m."""
        return M2I_WEIGHT * self.m2i + (1.0 - M2I_WEIGHT) * self.i2m

    def scaled(self, s: float) -> ChamferScore:
        """The same distances in pixels of an image ``s`` times as large."""
        return ChamferScore(self.plain * s, self.m2i * s, self.i2m * s, self.n_model, self.n_image)


def lookup(field: np.ndarray, uv: np.ndarray, outside: float) -> np.ndarray:
    """Nearest-pixel values of ``field`` (H, W) at uv (..., 2); ``outside`` off the image."""
    H, W = field.shape[-2:]
    u = np.rint(uv[..., 0]).astype(np.int64)
    v = np.rint(uv[..., 1]).astype(np.int64)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    out = np.full(u.shape, outside, np.float32)
    out[ok] = field[v[ok], u[ok]]
    return out


def oriented_lookup(odt: np.ndarray, uv: np.ndarray, bins: np.ndarray, outside: float) -> np.ndarray:
    """Oriented distance at uv (..., N, 2) for points of orientation bin ``bins`` (N,)."""
    B, H, W = odt.shape
    u = np.rint(uv[..., 0]).astype(np.int64)
    v = np.rint(uv[..., 1]).astype(np.int64)
    ok = (u >= 0) & (u < W) & (v >= 0) & (v < H)
    flat = odt.reshape(-1)
    idx = (np.broadcast_to(bins, u.shape) * H + np.clip(v, 0, H - 1)) * W + np.clip(u, 0, W - 1)
    out = flat[idx]
    return np.where(ok, out, np.float32(outside))


def fast_oriented_lookup(em: EdgeMap, uv: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """``oriented_lookup`` for the hot loops: reads the padded maps of ``em`` (points more
    than ``LOOKUP_PAD`` px off the image read the border, i.e. the truncation value)."""
    flat, Hp, Wp, p = em.odt_padded
    u = uv[..., 0] + (p + 0.5)
    v = uv[..., 1] + (p + 0.5)
    np.clip(u, 0, Wp - 1, out=u)
    np.clip(v, 0, Hp - 1, out=v)
    idx = (bins * Hp + v.astype(np.int32)) * Wp + u.astype(np.int32)
    return flat.take(idx)


def model_to_image(
    em: EdgeMap, uv: np.ndarray, bins: np.ndarray | None = None, tau: float | None = DEFAULT_TAU
) -> np.ndarray:
    """Mean model -> image distance of point sets uv (..., N, 2) -> (...).

    With ``bins`` the oriented distance transform is read, else the plain one; ``tau``
    truncates (None: Eq. 1.1 exactly, off-image points cost the image diagonal).
    """
    H, W = em.shape
    outside = float(tau) if tau is not None else float(np.hypot(H, W))
    if bins is not None:
        d = oriented_lookup(em.odt, uv, bins, outside)
    else:
        d = lookup(em.dt, uv, outside)
    if tau is not None:
        d = np.minimum(d, tau)
    if d.shape[-1] == 0:
        return np.full(d.shape[:-1], outside, np.float32)
    return d.mean(axis=-1)


def image_to_model(
    em: EdgeMap,
    uv: np.ndarray,
    tau: float = DEFAULT_TAU,
    grow: float = 0.05,
    region: tuple[float, float, float, float] | None = None,
) -> tuple[float, int]:
    """Mean truncated distance from the image edges inside the model's box to the model.

    ``uv`` (N, 2) are the projected model edge points; the box is their extent grown by
    ``grow`` of its size on every side (or ``region`` [x, y, w, h] when given). Returns
    (mean distance, number of image edge pixels used); no edge pixel at all gives (tau, 0).
    """
    H, W = em.shape
    if len(uv) == 0:
        return float(tau), 0
    if region is None:
        x0, y0 = uv.min(0)
        x1, y1 = uv.max(0)
        gx, gy = grow * (x1 - x0), grow * (y1 - y0)
        x0, x1, y0, y1 = x0 - gx, x1 + gx, y0 - gy, y1 + gy
    else:
        x0, y0, w, h = region
        x1, y1 = x0 + w, y0 + h
    c0, c1 = max(0, int(np.floor(x0))), min(W, int(np.ceil(x1)) + 1)
    r0, r1 = max(0, int(np.floor(y0))), min(H, int(np.ceil(y1)) + 1)
    if c1 <= c0 or r1 <= r0:
        return float(tau), 0
    sub = em.edges[r0:r1, c0:c1]
    n = int(sub.sum())
    if n == 0:
        return float(tau), 0
    # Rasterise the model points on the box's grid and take their distance transform.
    canvas = np.zeros(sub.shape, bool)
    u = np.rint(uv[:, 0]).astype(np.int64) - c0
    v = np.rint(uv[:, 1]).astype(np.int64) - r0
    ok = (u >= 0) & (u < canvas.shape[1]) & (v >= 0) & (v < canvas.shape[0])
    canvas[v[ok], u[ok]] = True
    dt = distance_transform(canvas, tau)
    return float(np.minimum(dt[sub], tau).mean()), n


def score_points(em: EdgeMap, uv: np.ndarray, bins: np.ndarray, tau: float = DEFAULT_TAU, region=None) -> ChamferScore:
    """Plain Eq. 1.1 and the robust distances of one projected point set (N, 2)."""
    plain = float(model_to_image(em, uv, None, None))
    m2i = float(model_to_image(em, uv, bins, tau))
    i2m, n_img = image_to_model(em, uv, tau, region=region)
    return ChamferScore(plain, m2i, i2m, int(len(uv)), n_img)


def draw_overlay(
    image: np.ndarray, template, pose: Pose, K: Intrinsics, color=(0.1, 1.0, 0.2), lod: str = "search"
) -> np.ndarray:
    """The image with the template's visible edges for ``pose`` drawn over it (Hou et al.
    Fig. 1.5). ``image`` is an engine float image (H, W, C); returns a new RGB float image.
    ``template`` is an ``engine.core.mesh.Template`` (or a LabeledMesh)."""
    from engine.render.renderer import get_renderer

    from .model_edges import model_edges, visible_points

    mesh = template.mesh(lod) if hasattr(template, "mesh") else template
    img = np.asarray(image, dtype=np.float32)
    if img.ndim == 2:
        img = img[:, :, None]
    if img.shape[2] == 1:
        img = np.repeat(img, 3, axis=2)
    out = np.ascontiguousarray(img[:, :, :3]).copy()
    H, W = out.shape[:2]
    Kimg = Intrinsics(K.fx, K.fy, K.cx, K.cy, W, H)
    g = get_renderer().render(mesh, pose, Kimg)
    me = model_edges(mesh)
    idx = visible_points(me, pose, Kimg, g.depth)
    from .model_edges import project_points

    uv, z = project_points(me.points[idx], pose.R, pose.t, Kimg)
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    ok = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    mark = np.zeros((H, W), np.uint8)
    mark[v[ok], u[ok]] = 1
    # Thicken with the image size so the lines stay visible on large photos.
    r = max(1, int(round(max(H, W) / 400)))
    if r > 1:
        mark = cv2.dilate(mark, np.ones((r, r), np.uint8))
    out[mark.astype(bool)] = np.asarray(color, np.float32)
    return out
