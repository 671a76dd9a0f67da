"""Viewpoint library of a template: which edge points it shows from each of many viewpoints.

For a grid of viewpoints (azimuth every ``AZ_STEP`` = 10 deg over the full circle x
``ELEVATIONS`` 0-40 deg) the template's search mesh is rendered once at a reference camera
(depth only matters) and up to ``MAX_POINTS`` of the visible crease + silhouette edge points
are kept (the view's 4 extreme points always among them), with their 2D layout *normalised
to their own box*: ``n = (uv - box_centre) / sqrt(box_w * box_h)``. For an image box,
``place_views`` re-projects every view's points at once from the distance that box implies
(perspective of a near vehicle) and a coarse search places the layouts into the box by a
similarity (scale + shift) - nothing is rendered per image.

Worked number: the reference camera is 192 x 144 px with f = 230.4 px (the contract default)
at ``distance = 2.4 * length``; a 4.7 m sedan side view (azimuth 90) then spans about 96 px,
half the width. A view's 3D pose for an image box of size ``s_img`` px under focal ``f`` is
the reference pose moved to ``distance = d_ref * (f / f_ref) * (s_ref / s_img)``.

Built once per process per geometry and cached on disk under
``<cache>/pose_library`` (``set_cache_dir``: the app's ``VMATCH_CACHE_DIR``, default
``~/.cache/vmatch``), keyed by the geometry hash.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from engine.core.camera import Intrinsics, Pose, look_at
from engine.core.mesh import LabeledMesh

from .edges import N_ORIENT, orientation_bin
from .model_edges import ModelEdges, geometry_hash, image_orientation, model_edges, project_points, visible_points

LIBRARY_VERSION = 4
REF_W, REF_H = 192, 144
AZ_STEP = 10.0
ELEVATIONS = (0.0, 8.0, 16.0, 24.0, 32.0, 40.0)
MAX_POINTS = 160  # points per view used by the coarse search


@dataclass
class ViewLibrary:
    """Per-view data of one template (V views, P padded points per view)."""

    key: str
    azimuth: np.ndarray  # (V,) deg
    elevation: np.ndarray  # (V,) deg
    ref_distance: float  # m
    ref_K: Intrinsics
    target: np.ndarray  # (3,) vehicle point the reference cameras look at
    norm_uv: np.ndarray  # (V, P, 2) float32 normalised layout (padded)
    bins: np.ndarray  # (V, P) int orientation bins
    weight: np.ndarray  # (V, P) float32, 1 for real points, 0 for padding
    point_idx: np.ndarray  # (V, P) int index into ModelEdges.points (padding repeats)
    box_size: np.ndarray  # (V,) sqrt(w h) of the view's box at the reference, px
    box_aspect: np.ndarray  # (V,) w / h
    target_offset: np.ndarray  # (V, 2) (target pixel - box centre) / box_size

    points3d: np.ndarray | None = None  # (V, P, 3) vehicle-frame points (filled on load)
    extent: np.ndarray | None = None  # (3,) the mesh's bounding-box size

    @property
    def n_views(self) -> int:
        """Viewpoints in the library (azimuths x elevations)."""
        return int(len(self.azimuth))


@dataclass
class PlacedViews:
    """All views of a library re-projected for one image box (perspective of the right
    distance): layouts normalised to their box, as ``ViewLibrary.norm_uv``."""

    norm_uv: np.ndarray  # (V, P, 2) float32
    distance: np.ndarray  # (V,) m, the distance the layout was projected at
    box_size: np.ndarray  # (V,) px, sqrt(w h) of the projected box at that distance
    target_offset: np.ndarray  # (V, 2) (target pixel - box centre) / box_size

    def pose_for_box(self, lib: ViewLibrary, view: int, centre_uv, size_px: float, K: Intrinsics) -> Pose:
        """The pose that puts library ``view`` at ``centre_uv`` with the box ``size_px`` across."""
        d = float(self.distance[view]) * float(self.box_size[view]) / max(float(size_px), 1e-6)
        tgt_uv = np.asarray(centre_uv, float) + float(size_px) * self.target_offset[view]
        return aimed_pose(float(lib.azimuth[view]), float(lib.elevation[view]), d, lib.target, K, tgt_uv)


def place_views(lib: ViewLibrary, K: Intrinsics, box) -> PlacedViews:
    """Re-project every view's points at the distance the box implies, all views at once.

    The reference layouts were drawn from ``2.4 x length``; a vehicle filling a wide-angle
    frame from nearby shows stronger perspective (its near end looms larger), so the layout
    used to score a box is projected anew from the distance that box's size implies, with
    the camera aimed at the box centre."""
    x, y, w, h = box
    size = math.sqrt(max(w * h, 1.0))
    centre = np.array([x + w / 2 - 0.5, y + h / 2 - 0.5])
    f_ratio = math.sqrt(K.fx * K.fy) / math.sqrt(lib.ref_K.fx * lib.ref_K.fy)
    d = lib.ref_distance * f_ratio * lib.box_size / size  # (V,)
    d = np.maximum(d, 0.75 * float(np.linalg.norm(lib.extent)) if lib.extent is not None else d)
    a, e = np.radians(lib.azimuth), np.radians(lib.elevation)
    dirs = np.stack([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)], axis=1)
    C = lib.target[None, :] + d[:, None] * dirs  # (V, 3)
    z = -dirs
    xax = np.cross(z, np.array([0.0, 0.0, 1.0]))
    xax /= np.maximum(np.linalg.norm(xax, axis=1, keepdims=True), 1e-12)
    yax = np.cross(z, xax)
    R0 = np.stack([xax, yax, z], axis=1)  # (V, 3, 3) rows = camera axes
    ray = np.array([(centre[0] - K.cx) / K.fx, (centre[1] - K.cy) / K.fy, 1.0])
    ray /= np.linalg.norm(ray)
    R = _rotation_between(np.array([0.0, 0.0, 1.0]), ray)[None] @ R0
    t = -np.einsum("vij,vj->vi", R, C)
    X = lib.points3d  # (V, P, 3)
    Xc = np.einsum("vij,vpj->vpi", R, X) + t[:, None, :]
    zc = np.maximum(Xc[..., 2], 1e-3)
    uv = np.stack([K.fx * Xc[..., 0] / zc + K.cx, K.fy * Xc[..., 1] / zc + K.cy], axis=-1)
    wt = lib.weight[..., None] > 0
    big = np.where(wt, uv, np.nan)
    lo, hi = np.nanmin(big, axis=1), np.nanmax(big, axis=1)
    lo, hi = np.nan_to_num(lo), np.nan_to_num(hi)
    c = (lo + hi) / 2
    bw = np.maximum(hi - lo, 1e-3)
    s = np.sqrt(bw[:, 0] * bw[:, 1])
    tc = lib.target[None, :] @ np.swapaxes(R, 1, 2)
    tc = tc[:, 0, :] + t
    tuv = np.stack([K.fx * tc[:, 0] / tc[:, 2] + K.cx, K.fy * tc[:, 1] / tc[:, 2] + K.cy], axis=1)
    norm = ((uv - c[:, None, :]) / s[:, None, None]).astype(np.float32)
    return PlacedViews(norm, d, s, (tuv - c) / s[:, None])


def aimed_pose(azimuth_deg: float, elevation_deg: float, distance_m: float, target, K: Intrinsics, target_uv) -> Pose:
    """Camera at (azimuth, elevation, distance) from ``target`` (vehicle frame), turned about
    its own centre so that ``target`` projects to pixel ``target_uv`` (viewpoint unchanged:
    azimuth/elevation are properties of the camera centre only)."""
    base = look_at(azimuth_deg, elevation_deg, distance_m, target)
    C = base.camera_center
    ray = np.array([(target_uv[0] - K.cx) / K.fx, (target_uv[1] - K.cy) / K.fy, 1.0])
    ray /= np.linalg.norm(ray)
    Q = _rotation_between(np.array([0.0, 0.0, 1.0]), ray)
    R = Q @ base.R
    return Pose(R, -R @ C)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector a onto unit vector b."""
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    s = float(np.linalg.norm(v))
    if s < 1e-12:
        return np.eye(3)
    Kx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + Kx + Kx @ Kx * ((1 - c) / (s * s))


_cache_root: Path | None = None  # set_cache_dir (None: ~/.cache/vmatch)


def set_cache_dir(folder: str | os.PathLike | None) -> None:
    """Keep built libraries under ``folder``/pose_library from now on (the app passes its
    ``VMATCH_CACHE_DIR`` setting; None or blank: ``~/.cache/vmatch``)."""
    global _cache_root
    text = "" if folder is None else str(folder).strip()
    _cache_root = Path(text) if text else None


def cache_dir() -> Path:
    """The disk cache root in force (``set_cache_dir``; default ``~/.cache/vmatch``)."""
    return _cache_root if _cache_root is not None else Path.home() / ".cache" / "vmatch"


_libs: dict[str, ViewLibrary] = {}
_lock = threading.Lock()


def view_library(mesh: LabeledMesh, use_disk: bool = True) -> ViewLibrary:
    """The viewpoint library of ``mesh`` (memory cache, then disk cache, then built)."""
    key = f"v{LIBRARY_VERSION}-{geometry_hash(mesh)}"
    with _lock:
        lib = _libs.get(key)
        if lib is not None:
            return lib
        path = cache_dir() / "pose_library" / f"{key}.npz"
        if use_disk and path.is_file():
            try:
                lib = _load(path, key)
            except Exception:  # a corrupt or foreign cache file: rebuild it
                lib = None
        if lib is None:
            lib = _build(mesh, key)
            if use_disk:
                try:
                    _save(path, lib)
                except OSError:  # read-only home: the memory cache still works
                    pass
        me = model_edges(mesh)
        lib.points3d = me.points[lib.point_idx]
        lib.extent = me.extent
        _libs[key] = lib
        return lib


def _build(mesh: LabeledMesh, key: str) -> ViewLibrary:
    from engine.render.renderer import get_renderer

    me: ModelEdges = model_edges(mesh)
    K = Intrinsics.default(REF_W, REF_H)
    length = float(me.extent.max())
    d_ref = 2.4 * length
    target = me.centre.copy()
    az = np.arange(0.0, 360.0, AZ_STEP)
    A, E = np.meshgrid(az, np.asarray(ELEVATIONS, float), indexing="ij")
    A, E = A.reshape(-1), E.reshape(-1)
    V, P = len(A), MAX_POINTS
    norm_uv = np.zeros((V, P, 2), np.float32)
    bins = np.zeros((V, P), np.int16)
    weight = np.zeros((V, P), np.float32)
    pidx = np.zeros((V, P), np.int64)
    box_size = np.zeros(V)
    aspect = np.zeros(V)
    offset = np.zeros((V, 2))
    rend = get_renderer()
    for i in range(V):
        pose = look_at(float(A[i]), float(E[i]), d_ref, target)
        g = rend.render(mesh, pose, K)
        idx = visible_points(me, pose, K, g.depth)
        if len(idx) == 0:
            continue
        uv, _ = project_points(me.points[idx], pose.R, pose.t, K)
        lo, hi = uv.min(0), uv.max(0)
        w, h = max(hi[0] - lo[0], 1e-3), max(hi[1] - lo[1], 1e-3)
        c = (lo + hi) / 2
        s = math.sqrt(w * h)
        box_size[i], aspect[i] = s, w / h
        tuv, _ = project_points(target[None], pose.R, pose.t, K)
        offset[i] = (tuv[0] - c) / s
        # Even subsample along the point order (points of one edge are contiguous, so a
        # stride keeps every part of the outline represented).
        if len(idx) <= P:
            take = idx
        else:
            # The 4 extreme points are always kept, so the subset spans the view's full box.
            ext = np.unique(np.r_[uv.argmin(0), uv.argmax(0)])
            rest = np.setdiff1d(np.arange(len(idx)), ext)
            rest = rest[np.linspace(0, len(rest) - 1, P - len(ext)).round().astype(np.int64)]
            take = idx[np.sort(np.r_[ext, rest])]
        n = len(take)
        ang = image_orientation(me, take, pose, K)
        uvt, _ = project_points(me.points[take], pose.R, pose.t, K)
        norm_uv[i, :n] = (uvt - c) / s
        bins[i, :n] = orientation_bin(ang, N_ORIENT)
        weight[i, :n] = 1.0
        pidx[i, :n] = take
        if n < P:  # pad with copies of the first point (weight 0)
            norm_uv[i, n:] = norm_uv[i, 0]
            bins[i, n:] = bins[i, 0]
            pidx[i, n:] = take[0]
    return ViewLibrary(key, A, E, d_ref, K, target, norm_uv, bins, weight, pidx, box_size, aspect, offset)


def _save(path: Path, lib: ViewLibrary) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
    np.savez_compressed(
        tmp,
        azimuth=lib.azimuth,
        elevation=lib.elevation,
        ref_distance=lib.ref_distance,
        ref_K=np.array([lib.ref_K.fx, lib.ref_K.fy, lib.ref_K.cx, lib.ref_K.cy, lib.ref_K.width, lib.ref_K.height]),
        target=lib.target,
        norm_uv=lib.norm_uv,
        bins=lib.bins,
        weight=lib.weight,
        point_idx=lib.point_idx,
        box_size=lib.box_size,
        box_aspect=lib.box_aspect,
        target_offset=lib.target_offset,
    )
    os.replace(tmp, path)


def _load(path: Path, key: str) -> ViewLibrary:
    z = np.load(path)
    k = z["ref_K"]
    K = Intrinsics(float(k[0]), float(k[1]), float(k[2]), float(k[3]), int(k[4]), int(k[5]))
    return ViewLibrary(
        key,
        z["azimuth"],
        z["elevation"],
        float(z["ref_distance"]),
        K,
        z["target"],
        z["norm_uv"],
        z["bins"],
        z["weight"],
        z["point_idx"],
        z["box_size"],
        z["box_aspect"],
        z["target_offset"],
    )
