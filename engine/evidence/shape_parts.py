"""The template's pieces for engine.evidence.shape_fit: split points, the piecewise stretch, the
edge points a stretched template shows, and the crop's edges without the road.

Frame: the vehicle frame of engine.core.camera (metres, +x forward, +y left, +z up, origin on
the ground under the centre). ``theta[:6]`` = (ln s_f, ln s_c, ln s_r, ln s_y, ln s_lo, ln s_hi)
as in engine.evidence.shape_fit; ``theta[6:9]`` a small rotation (rad, camera frame).

Worked number: the sedan's split points are x_r = -1.68, x_f = 1.35 m (its window part's x
extent) and z_b = 0.906 m (the window part's lowest point); a point at x = 2.0 m (on the
bonnet) under s_f = 1.1 moves to x_m + (x_f - x_m) + 1.1 (2.0 - x_f) = 2.065 m (x_m = -0.165).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import PART_WINDOW, Template
from engine.pose.edges import N_ORIENT, EdgeMap, orientation_bin
from engine.pose.model_edges import image_orientation, model_edges, visible_points

MAX_POINTS = 250  # model edge points kept (evenly spread over the visible ones)
GROUND_GROW = 0.05  # the vehicle box off_the_ground keeps, grown by this share of each size


@dataclass(frozen=True)
class Landmarks:
    """A template's split points (metres, vehicle frame): x_min < x_r < x_f < x_max, 0 < z_b < z_max."""

    x_min: float
    x_r: float
    x_f: float
    x_max: float
    half_width: float
    z_b: float
    z_max: float

    def measure(self, s: np.ndarray) -> dict[str, float]:
        """Stretched lengths (metres, up to the unknown common scale) for stretches ``s``
        (s_f, s_c, s_r, s_y, s_lo, s_hi): front, cabin, rear, length, width, body, greenhouse, height."""
        f, c, r = s[0] * (self.x_max - self.x_f), s[1] * (self.x_f - self.x_r), s[2] * (self.x_r - self.x_min)
        lo, hi = s[4] * self.z_b, s[5] * (self.z_max - self.z_b)
        return {
            "front": f,
            "cabin": c,
            "rear": r,
            "length": f + c + r,
            "width": s[3] * 2.0 * self.half_width,
            "body": lo,
            "greenhouse": hi,
            "height": lo + hi,
        }


@lru_cache(maxsize=32)
def _landmarks(template: Template) -> Landmarks:
    m = template.render
    V = m.vertices
    win = np.unique(m.faces[m.face_parts == PART_WINDOW])
    W = V[win] if len(win) else V
    lo, hi = V.min(0), V.max(0)
    span = hi[0] - lo[0]
    # Without windows (a user mesh): thirds of the length, the beltline at 60 % of the height.
    x_r = float(W[:, 0].min()) if len(win) else lo[0] + span / 3
    x_f = float(W[:, 0].max()) if len(win) else hi[0] - span / 3
    z_b = float(W[:, 2].min()) if len(win) else 0.6 * hi[2]
    return Landmarks(float(lo[0]), x_r, x_f, float(hi[0]), float(max(-lo[1], hi[1])), z_b, float(hi[2]))


def landmarks(template: Template) -> Landmarks:
    """The template's split points (cached per template object)."""
    return _landmarks(template)


def deform(X: np.ndarray, lm: Landmarks, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points X (N, 3) stretched by ``theta``'s six ln-stretches, and dX'/d(ln s) (N, 3, 6)."""
    s = np.exp(theta[:6])
    x, y, z = X[:, 0], X[:, 1], X[:, 2]
    xm = 0.5 * (lm.x_r + lm.x_f)
    xc = np.clip(x, lm.x_r, lm.x_f) - xm
    xf = np.maximum(x - lm.x_f, 0.0)
    xr = np.minimum(x - lm.x_r, 0.0)
    zl = np.minimum(z, lm.z_b)
    zh = np.maximum(z - lm.z_b, 0.0)
    out = np.stack([xm + s[1] * xc + s[0] * xf + s[2] * xr, s[3] * y, s[4] * zl + s[5] * zh], axis=1)
    J = np.zeros((len(X), 3, 6))
    J[:, 0, 0], J[:, 0, 1], J[:, 0, 2] = s[0] * xf, s[1] * xc, s[2] * xr
    J[:, 1, 3] = s[3] * y
    J[:, 2, 4], J[:, 2, 5] = s[4] * zl, s[5] * zh
    return out, J


def rodrigues(w: np.ndarray) -> np.ndarray:
    a = float(np.linalg.norm(w))
    if a < 1e-12:
        return np.eye(3)
    k = w / a
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(a) * Kx + (1 - math.cos(a)) * Kx @ Kx


def _local_scales(X: np.ndarray, lm: Landmarks, theta: np.ndarray) -> np.ndarray:
    """The stretch (sx, sy, sz) of the piece each point (N, 3) lies in, (N, 3)."""
    s = np.exp(theta[:6])
    sx = np.where(X[:, 0] > lm.x_f, s[0], np.where(X[:, 0] < lm.x_r, s[2], s[1]))
    sz = np.where(X[:, 2] > lm.z_b, s[5], s[4])
    return np.stack([sx, np.full(len(X), s[3]), sz], axis=1)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)


def turned(pose: Pose, theta: np.ndarray, centre: np.ndarray) -> Pose:
    """``pose`` with theta's rotation correction (about the camera point ``centre``)."""
    Rd = rodrigues(theta[6:9])
    return Pose(Rd @ pose.R, Rd @ (pose.t - centre) + centre)


def visible_stretched(template: Template, lm: Landmarks, theta: np.ndarray, pose: Pose, K: Intrinsics):
    """Indices (at most MAX_POINTS) and orientation bins of the template's edge points seen
    when it is stretched by ``theta``: silhouettes and the depth test are those of the
    stretched mesh (a stretch S turns normals by S^-T and moves a rounded roof's silhouette),
    the depth rendered from a copy of the search mesh with its vertices stretched."""
    from engine.core.mesh import LabeledMesh
    from engine.pose.model_edges import ModelEdges
    from engine.render.renderer import get_renderer

    mesh = template.search
    me = model_edges(mesh)
    if np.any(theta[:6] != 0):
        S = _local_scales(me.points, lm, theta)
        pts = deform(me.points, lm, theta)[0]
        me = ModelEdges(
            key=me.key + "|stretched",
            points=pts,
            directions=_unit(me.directions * S),
            normal_a=_unit(me.normal_a / S),
            normal_b=_unit(me.normal_b / S),
            crease=me.crease,
            spacing_m=me.spacing_m,
            centre=me.centre,
            extent=np.ptp(pts, axis=0),
        )
        stretched = LabeledMesh(
            mesh.key + "@evidence-shape", deform(mesh.vertices, lm, theta)[0], mesh.faces, mesh.face_parts
        )
        stretched.__dict__["corner_normals"] = mesh.corner_normals  # only its depth is read
        mesh = stretched
    g = get_renderer().render(mesh, pose, K)
    idx = visible_points(me, pose, K, g.depth)
    if len(idx) > MAX_POINTS:
        idx = idx[np.linspace(0, len(idx) - 1, MAX_POINTS).round().astype(np.int64)]
    return idx, orientation_bin(image_orientation(me, idx, pose, K), N_ORIENT)


def off_the_ground(em: EdgeMap, lm: Landmarks, pose: Pose, K: Intrinsics, grow: float = GROUND_GROW) -> EdgeMap:
    """``em`` without the edges of the ground around the vehicle: a pixel whose ray meets the
    ground (z = 0) before it meets the vehicle's box (the template's, grown by ``grow`` of each
    size) sees the road there (the car's cast shadow, lane markings), which the template has no
    edge for and which, pulled in by the image -> model term, made the car read taller. The
    distance maps are rebuilt from the edges kept. Worked number: a camera 2 m up, 10 m in
    front: a pixel meeting the ground 6 m in front of a 4.7 m car is road, one that meets
    the box first is kept."""
    from engine.pose.edges import distance_transform

    H, W = em.shape
    C = pose.camera_center
    vs, us = np.mgrid[0:H, 0:W]
    rays = np.stack([(us - K.cx) / K.fx, (vs - K.cy) / K.fy, np.ones_like(us, dtype=np.float64)], -1) @ pose.R
    dz = rays[..., 2]
    t_ground = np.where(dz < -1e-9, -C[2] / np.where(dz < -1e-9, dz, -1.0), np.inf)
    half = np.array([0.5 * (lm.x_max - lm.x_min), lm.half_width, 0.5 * lm.z_max]) * (1.0 + grow)
    mid = np.array([0.5 * (lm.x_max + lm.x_min), 0.0, 0.5 * lm.z_max])
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (mid - half - C) / rays
        t2 = (mid + half - C) / rays
    t_in = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_out = np.nanmin(np.maximum(t1, t2), axis=-1)
    hits_box = (t_out >= max(t_in.min(), 0.0)) & (t_out >= t_in) & (t_in < t_ground)
    keep = em.edges & ~(np.isfinite(t_ground) & ~hits_box)
    if keep.sum() == em.edges.sum():
        return em
    bins = np.where(keep, em.orient_bin, -1).astype(np.int16)
    trunc = em.truncate
    odt = np.empty_like(em.odt)
    for b in range(em.odt.shape[0]):
        near = keep & ((bins == b) | (bins == (b - 1) % N_ORIENT) | (bins == (b + 1) % N_ORIENT))
        odt[b] = distance_transform(near, trunc)
    return EdgeMap(keep, bins, distance_transform(keep, trunc), odt, em.thresholds, trunc)
