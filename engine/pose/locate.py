"""Finding the vehicle in an image without a box: chamfer template search over positions,
sizes and viewpoints (no learned detector, nothing to download).

Every template's viewpoint library (``engine.pose.library``) supplies outline layouts -
every ``SHAPE_AZ_STEP`` deg of azimuth at ``SHAPE_ELEVATIONS`` - normalised to their box.
Each layout is placed at a grid of positions and sizes and scored by the mean *oriented*
distance of its points to the image edges, truncated at tau = 6 % of the placement's size
and divided by tau (0 = every point on a like-oriented edge, 1 = nothing fits), so small and
large placements are judged alike. Coarse to fine: all placements at half the locate size
with 20 points per layout, then the best ``FINE_KEEP`` adjusted (position, size +- 5 %) at
the locate size with all 160 points; non-maximum suppression (IoU 0.5) gives the boxes. The
pose search then picks one of them by its coarse template score.

Sizes ``sqrt(w h)`` span 20-75 % of the image's longer side (the photo is assumed to be *of*
a vehicle; pass a bbox for small ones) and boxes must lie inside the image. Worked number:
a 640x480 photo is searched at 80x60 and then 160x120 px; a side view spanning half the
width (320 px, aspect 2.7) has size 320 / sqrt(2.7) = 195 px, 30 % of the longer side.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from engine.core.mesh import Template

from .chamfer import fast_oriented_lookup
from .edges import edge_map
from .library import view_library

LOCATE_SIZE = 160
TAU_FRAC = 0.06  # truncation distance as a fraction of the placement's size
SHAPE_AZ_STEP = 20.0  # views used: every 20 deg of azimuth ...
SHAPE_ELEVATIONS = (8.0, 24.0)  # ... at these elevations
COARSE_STRIDE = 8  # every 8th library point (20 per view) on the coarse level
COARSE_KEEP = 4  # best placements kept per (template, size) on the coarse level
FINE_KEEP = 40  # placements re-scored on the fine level


@dataclass
class LocatedBox:
    """A candidate vehicle box without a caller's box: its score, template and azimuth."""

    bbox: tuple[float, float, float, float]  # [x, y, w, h] in the caller's pixels
    score: float  # truncated oriented m2i / tau (0 perfect, 1 nothing fits)
    template: str
    azimuth_deg: float


def _resized_edges(image: np.ndarray, long_side: int):
    H, W = image.shape[:2]
    s = long_side / max(H, W)
    small = cv2.resize(
        np.ascontiguousarray(image), (max(1, round(W * s)), max(1, round(H * s))), interpolation=cv2.INTER_AREA
    )
    if small.ndim == 2:
        small = small[:, :, None]
    return edge_map(small, truncate=None), s


def _score(em, nuv, bins, wts, centres, sizes):
    """Relative truncated oriented m2i of layouts (V, P, 2) at centres (N, 2) and sizes (N,)
    -> (V, N)."""
    uv = centres[None, :, None, :] + sizes[None, :, None, None] * nuv[:, None, :, :]
    tau = (TAU_FRAC * sizes)[None, :, None]
    d = np.minimum(fast_oriented_lookup(em, uv, bins[:, None, :]), tau) / tau
    return np.einsum("vnp,vp->vn", d, wts) / np.maximum(wts.sum(-1), 1.0)[:, None]


def locate_vehicle(
    image: np.ndarray,
    templates: list[Template],
    max_candidates: int = 3,
    min_size: float = 0.2,
    max_size: float = 0.75,
    n_sizes: int = 6,
) -> list[LocatedBox]:
    """Candidate vehicle boxes, best first (see module docstring).

    Box sizes ``sqrt(w h)`` range over ``min_size``-``max_size`` of the image's longer side.
    A placement (view, size, position) scores the mean *oriented* distance of its points to
    the image edges, truncated at tau = 6 % of its size and divided by tau, so that small
    and large placements are judged alike. Coarse to fine: a dense search at half the
    locate size with few points per view, then the best placements re-scored and adjusted
    (position, size) at the locate size with more points; non-maximum suppression gives
    the boxes."""
    H, W = image.shape[:2]
    em_c, s_c = _resized_edges(image, LOCATE_SIZE // 2)
    em_f, s_f = _resized_edges(image, LOCATE_SIZE)
    hc, wc = em_c.shape
    h, w = em_f.shape
    sizes = np.geomspace(min_size, max_size, n_sizes) * max(hc, wc)
    coarse = []  # (score, template index, view, cu, cv, size) at the coarse level
    layouts = []
    for ti, tpl in enumerate(templates):
        lib = view_library(tpl.search)
        grid = np.unique(lib.elevation)
        els = [grid[np.argmin(np.abs(grid - e))] for e in SHAPE_ELEVATIONS]  # nearest in the library
        views = np.flatnonzero(np.isin(lib.elevation, els) & (np.abs(lib.azimuth % SHAPE_AZ_STEP) < 1e-6))
        layouts.append((lib, views))
        nuv = lib.norm_uv[views, ::COARSE_STRIDE].astype(np.float32)
        bins = lib.bins[views, ::COARSE_STRIDE].astype(np.int32)
        wts = lib.weight[views, ::COARSE_STRIDE]
        lo, hi = nuv.min(1), nuv.max(1)
        for size in sizes:
            step = max(2.5, 0.15 * size)
            C = (
                np.stack(np.meshgrid(np.arange(0.0, wc, step), np.arange(0.0, hc, step), indexing="xy"), -1)
                .reshape(-1, 2)
                .astype(np.float32)
            )
            sc = _score(em_c, nuv, bins, wts, C, np.full(len(C), size, np.float32))
            # Boxes must lie inside the image (a vehicle cut by the frame needs a bbox).
            b0 = C[None] + size * lo[:, None, :]
            b1 = C[None] + size * hi[:, None, :]
            inside = (b0[..., 0] >= -1) & (b0[..., 1] >= -1) & (b1[..., 0] <= wc) & (b1[..., 1] <= hc)
            sc = np.where(inside, sc, np.inf)
            k = min(COARSE_KEEP, sc.size)
            for flat in np.argpartition(sc, k - 1, axis=None)[:k]:
                vi, ni = divmod(int(flat), sc.shape[1])
                if np.isfinite(sc[vi, ni]):
                    coarse.append((float(sc[vi, ni]), ti, int(views[vi]), *C[ni], float(size)))
    coarse.sort(key=lambda c: c[0])
    # Fine level: the best coarse placements, each over a small grid of shifts and sizes.
    r = s_f / s_c
    g = np.array([-0.05, 0.0, 0.05], np.float32)
    jit = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)  # (size, du, dv)
    found = []
    for _, ti, v, cu, cv, size in coarse[:FINE_KEEP]:
        lib, _ = layouts[ti]
        nuv = lib.norm_uv[v : v + 1].astype(np.float32)
        sz = (size * r * (1 + jit[:, 0])).astype(np.float32)
        C = np.array([cu, cv], np.float32) * r + size * r * jit[:, 1:]
        sc = _score(em_f, nuv, lib.bins[v : v + 1].astype(np.int32), lib.weight[v : v + 1], C, sz)[0]
        j = int(np.argmin(sc))
        lo, hi = nuv[0].min(0), nuv[0].max(0)
        b0, b1 = C[j] + sz[j] * lo, C[j] + sz[j] * hi
        found.append((float(sc[j]), *b0, *b1, templates[ti].id, float(lib.azimuth[v])))
    found.sort(key=lambda f: f[0])
    picked: list[LocatedBox] = []
    boxes = []
    for sc, u0, v0, u1, v1, tid, az in found:
        b = (u0, v0, u1 - u0, v1 - v0)
        if any(box_iou(b, o) > 0.5 for o in boxes):
            continue
        boxes.append(b)
        x, y = max(0.0, (u0 + 0.5) / s_f - 0.5), max(0.0, (v0 + 0.5) / s_f - 0.5)
        bw, bh = min((u1 - u0) / s_f, W - x), min((v1 - v0) / s_f, H - y)
        picked.append(LocatedBox((float(x), float(y), float(bw), float(bh)), sc, tid, az))
        if len(picked) >= max_candidates:
            break
    return picked


def box_iou(a, b) -> float:
    """Intersection over union of two [x, y, w, h] boxes."""
    ax1, ay1 = a[0] + a[2], a[1] + a[3]
    bx1, by1 = b[0] + b[2], b[1] + b[3]
    iw = max(0.0, min(ax1, bx1) - max(a[0], b[0]))
    ih = max(0.0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0
