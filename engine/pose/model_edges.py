"""The 3D edges a template shows in a pose: creases, part boundaries and silhouettes.

A template's search mesh is turned once into a cloud of 3D *edge points* sampled along its
mesh edges (``ModelEdges``). Each point keeps the direction of its edge and the normals of
the two faces that meet there, so that for any camera centre C (vehicle frame):

* a **crease** point (dihedral angle above ``crease_deg``, a part boundary such as window /
  body, or an open border) is a candidate when at least one of its faces looks at C;
* a **silhouette** point is one whose two faces disagree: one faces C, the other faces away
  (sign of ``n . (C - X)`` differs).

Candidates are then culled by a depth test against a low-resolution depth render
(``engine.render.renderer``), which removes the far side and self-occlusion.

Worked number: a 4 x 1.8 x 1.4 m box seen from azimuth 30 deg, elevation 20 deg shows its 9
visible creases (3 faces: front, left side, top) - the 3 edges of the hidden corner are culled.
"""

from __future__ import annotations

import hashlib
import threading
from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import LabeledMesh

CREASE_DEG = 30.0


@dataclass
class ModelEdges:
    """Edge points of one mesh (vehicle frame, metres); arrays have one row per point."""

    key: str
    points: np.ndarray  # (N, 3)
    directions: np.ndarray  # (N, 3) unit, along the edge
    normal_a: np.ndarray  # (N, 3) unit normal of one face at the edge
    normal_b: np.ndarray  # (N, 3) the other face (== normal_a on open borders)
    crease: np.ndarray  # (N,) bool: always an edge when visible
    spacing_m: float
    centre: np.ndarray  # (3,) centre of the mesh's bounding box
    extent: np.ndarray  # (3,) bounding-box size (length, width, height)

    @property
    def n_points(self) -> int:
        """Sampled model edge points."""
        return int(len(self.points))

    def candidates(self, camera_center: np.ndarray) -> np.ndarray:
        """Bool (N,): points that are edges seen from ``camera_center`` before occlusion."""
        view = np.asarray(camera_center, dtype=np.float64)[None, :] - self.points
        sa = np.einsum("ij,ij->i", self.normal_a, view)
        sb = np.einsum("ij,ij->i", self.normal_b, view)
        facing = (sa > 0) | (sb > 0)
        silhouette = (sa > 0) != (sb > 0)
        return (self.crease & facing) | silhouette


def geometry_hash(mesh: LabeledMesh) -> str:
    """A short hash of a mesh's geometry and parts (cache key independent of ``mesh.key``)."""
    h = hashlib.sha1()
    h.update(np.ascontiguousarray(mesh.vertices, np.float64).round(6).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, np.int64).tobytes())
    h.update(np.ascontiguousarray(mesh.face_parts, np.int8).tobytes())
    return h.hexdigest()[:16]


_cache: dict[str, ModelEdges] = {}
_cache_lock = threading.Lock()


def model_edges(mesh: LabeledMesh, crease_deg: float = CREASE_DEG, points_per_length: int = 120) -> ModelEdges:
    """Edge points of ``mesh`` (cached per geometry), spaced ``length / points_per_length``."""
    key = f"{geometry_hash(mesh)}:{crease_deg}:{points_per_length}"
    with _cache_lock:
        hit = _cache.get(key)
    if hit is not None:
        return hit
    me = _build_model_edges(mesh, crease_deg, points_per_length, key)
    with _cache_lock:
        _cache[key] = me
    return me


def _build_model_edges(mesh: LabeledMesh, crease_deg: float, points_per_length: int, key: str) -> ModelEdges:
    V = mesh.vertices
    lo, hi = V.min(0), V.max(0)
    extent = hi - lo
    # Weld duplicated corners (meshes often split vertices at creases for flat shading);
    # adjacency must be found by position, not by index.
    tol = max(float(extent.max()), 1e-6) * 1e-5
    q = np.round(V / tol).astype(np.int64)
    _, weld = np.unique(q, axis=0, return_inverse=True)
    weld = weld.reshape(-1)
    F = weld[mesh.faces]
    fn = mesh.face_normals
    area2 = np.linalg.norm(
        np.cross(V[mesh.faces[:, 1]] - V[mesh.faces[:, 0]], V[mesh.faces[:, 2]] - V[mesh.faces[:, 0]]), axis=1
    )
    keep = area2 > 1e-12  # degenerate triangles carry no orientation
    fidx = np.flatnonzero(keep)
    F = F[keep]
    # All directed face edges -> undirected (a < b), grouped.
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    ef = np.concatenate([fidx, fidx, fidx])
    # Representative original vertex ids for positions.
    rep = np.zeros(weld.max() + 1, np.int64)
    rep[weld] = np.arange(len(weld))
    e_sorted = np.sort(e, axis=1)
    valid = e_sorted[:, 0] != e_sorted[:, 1]
    e_sorted, ef = e_sorted[valid], ef[valid]
    order = np.lexsort((e_sorted[:, 1], e_sorted[:, 0]))
    e_sorted, ef = e_sorted[order], ef[order]
    new = np.r_[True, (e_sorted[1:] != e_sorted[:-1]).any(1)]
    starts = np.flatnonzero(new)
    counts = np.diff(np.r_[starts, len(e_sorted)])
    edges = e_sorted[starts]
    fa = ef[starts]
    fb = np.where(counts >= 2, ef[np.minimum(starts + 1, len(ef) - 1)], fa)
    na, nb = fn[fa], fn[fb]
    cos_lim = np.cos(np.radians(crease_deg))
    parts = mesh.face_parts
    crease = (counts != 2) | ((na * nb).sum(1) < cos_lim) | (parts[fa] != parts[fb])
    # Drop edges inside flat regions (coplanar, same part): never a crease nor a silhouette
    # (the two normals are equal, so they cannot disagree about facing the camera).
    flat = ~crease & ((na * nb).sum(1) > 1 - 1e-6)
    sel = ~flat
    edges, na, nb, crease = edges[sel], na[sel], nb[sel], crease[sel]
    p0 = V[rep[edges[:, 0]]]
    p1 = V[rep[edges[:, 1]]]
    seg = p1 - p0
    length = np.linalg.norm(seg, axis=1)
    spacing = float(extent.max()) / points_per_length
    n_per = np.maximum(1, np.ceil(length / spacing).astype(np.int64))
    eid = np.repeat(np.arange(len(edges)), n_per)
    first = np.repeat(np.cumsum(n_per) - n_per, n_per)
    k = np.arange(len(eid)) - first
    frac = (k + 0.5) / n_per[eid]
    pts = p0[eid] + seg[eid] * frac[:, None]
    dirs = seg[eid] / np.maximum(length[eid], 1e-12)[:, None]
    return ModelEdges(
        key=key,
        points=pts,
        directions=dirs,
        normal_a=na[eid],
        normal_b=nb[eid],
        crease=crease[eid],
        spacing_m=spacing,
        centre=(lo + hi) / 2.0,
        extent=extent,
    )


def project_points(X: np.ndarray, R: np.ndarray, t: np.ndarray, K: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) vehicle points with one pose (R (3,3), t (3,)) or many (R (P,3,3), t (P,3)).

    Returns uv (..., N, 2) and camera depth z (..., N).
    """
    R, t = np.asarray(R), np.asarray(t)
    if R.ndim == 2:
        Xc = np.moveaxis(R @ X.T + t[:, None], 0, -1)
    else:
        # One (3P, 3) x (3, N) product for all poses: the local search scores 54 at a time.
        P = R.shape[0]
        Xc = np.moveaxis((R.reshape(P * 3, 3) @ X.T).reshape(P, 3, -1) + t[:, :, None], 1, -1)
    z = Xc[..., 2]
    zs = np.maximum(z, 1e-6)
    uv = np.empty(z.shape + (2,))
    np.divide(Xc[..., 0], zs, out=uv[..., 0])
    np.divide(Xc[..., 1], zs, out=uv[..., 1])
    uv[..., 0] = K.fx * uv[..., 0] + K.cx
    uv[..., 1] = K.fy * uv[..., 1] + K.cy
    return uv, z


def image_orientation(me: ModelEdges, idx: np.ndarray, pose: Pose, K: Intrinsics) -> np.ndarray:
    """Image orientation in degrees [0, 180) of the edge points ``idx`` under ``pose``."""
    X = me.points[idx]
    d = me.directions[idx] * me.spacing_m
    uv0, _ = project_points(X, pose.R, pose.t, K)
    uv1, _ = project_points(X + d, pose.R, pose.t, K)
    du = uv1 - uv0
    return np.degrees(np.arctan2(du[:, 1], du[:, 0])) % 180.0


def visible_points(me: ModelEdges, pose: Pose, K: Intrinsics, depth: np.ndarray, rel_tol: float = 0.015) -> np.ndarray:
    """Indices of the edge points seen under ``pose``, given the depth render ``depth``
    (H, W; +inf off the vehicle) made with intrinsics ``K``.

    A point counts as seen when it is a candidate edge (see ``ModelEdges.candidates``),
    projects inside the image and is not behind the rendered surface: its depth is at most
    the largest depth in its 3x3 pixel neighbourhood times (1 + rel_tol) - the neighbourhood
    keeps silhouette points, which lie on the boundary between vehicle and background.
    """
    cand = np.flatnonzero(me.candidates(pose.camera_center))
    if len(cand) == 0:
        return cand
    uv, z = project_points(me.points[cand], pose.R, pose.t, K)
    H, W = depth.shape
    u = np.rint(uv[:, 0]).astype(np.int64)
    v = np.rint(uv[:, 1]).astype(np.int64)
    inside = (z > 0) & (u >= 0) & (u < W) & (v >= 0) & (v < H)
    d = np.where(np.isfinite(depth), depth, np.float32(1e6)).astype(np.float32)
    dmax = cv2.dilate(d, np.ones((3, 3), np.uint8))
    ok = np.zeros(len(cand), bool)
    ui, vi = u[inside], v[inside]
    ok[inside] = z[inside] <= dmax[vi, ui] * (1 + rel_tol) + 0.02
    return cand[ok]
