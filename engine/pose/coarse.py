"""Coarse placement: every library view of a template placed into the box over a few scales
and shifts, scored all at once; the best distinct placements and the front/rear/mirror
alternatives of the best become 3D candidate poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.core.camera import Pose
from engine.core.mesh import Template

from .chamfer import ChamferScore, fast_oriented_lookup
from .edges import EdgeMap
from .library import ViewLibrary, place_views, view_library
from .work_frame import WorkFrame


def _jitters(scales, shifts) -> np.ndarray:
    s, dx, dy = np.meshgrid(np.asarray(scales), np.asarray(shifts), np.asarray(shifts), indexing="ij")
    return np.stack([s.ravel(), dx.ravel(), dy.ravel()], axis=1).astype(np.float32)


JITTER_WIDE = _jitters((0.9, 1.0, 1.1), (-0.06, 0.0, 0.06))
# A flip's stand-in views: the library views this near the flipped azimuth and the elevation.
NEAR_AZ_DEG = 15.0
NEAR_EL_DEG = 10.0
JITTER_FINE = _jitters((0.88, 0.94, 1.0, 1.06, 1.12), (-0.08, -0.04, 0.0, 0.04, 0.08))


def coarse_scores(
    lib: ViewLibrary, em: EdgeMap, box, jit: np.ndarray, views=None, stride: int = 1, layout: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Truncated oriented m2i of (view, jitter) placements of the library in ``box``.

    Placement: ``uv = centre + size * (shift + scale * norm_uv)``, size = sqrt(w h) of the
    box, (shift, scale) the rows of ``jit``; ``views`` selects views (default all), ``stride``
    thins their points; ``layout`` (V, P, 2) replaces the library's reference layouts.
    Returns (scores (V, J), placements (V, J, 3) = (u, v, size)).
    """
    x, y, w, h = box
    size = math.sqrt(max(w * h, 1.0))
    c = np.array([x + w / 2 - 0.5, y + h / 2 - 0.5], np.float32)
    vsel = np.arange(lib.n_views) if views is None else np.asarray(views)
    nuv = (lib.norm_uv if layout is None else layout)[vsel, ::stride]
    bins = lib.bins[vsel, ::stride].astype(np.int32)
    wts = lib.weight[vsel, ::stride]
    sz = (size * jit[:, 0]).astype(np.float32)  # (J,)
    cen = (c[None, :] + size * jit[:, 1:]).astype(np.float32)  # (J, 2)
    uv = cen[None, :, None, :] + sz[None, :, None, None] * nuv[:, None, :, :]  # (V,J,P,2)
    d = fast_oriented_lookup(em, uv, bins[:, None, :])
    sc = np.einsum("vjp,vp->vj", d, wts) / np.maximum(wts.sum(-1), 1.0)[:, None]
    place = np.concatenate(
        [np.broadcast_to(cen[None], sc.shape + (2,)), np.broadcast_to(sz[None, :, None], sc.shape + (1,))], axis=-1
    )
    return sc, place


@dataclass
class Candidate:
    """A template placed in the work frame: its pose, fine-level score and coarse m2i."""

    template: Template
    pose: Pose
    score: ChamferScore | None  # robust score at the fine level (None: not scored yet)
    coarse: float  # coarse-search m2i
    view: int = -1
    visible: np.ndarray | None = None  # the library view's visible point subset


def flip_azimuths(a: float) -> list[float]:
    """Front/rear and mirror alternatives of azimuth ``a``: 180 - a, a + 180, -a (mod 360)."""
    return [(180.0 - a) % 360.0, (a + 180.0) % 360.0, (-a) % 360.0]


def template_candidates(
    tpl: Template, wf: WorkFrame, n_keep: int = 3, n_fine_views: int = 14, box=None, sides=None
) -> list[Candidate]:
    """Coarse search of one template in a work frame: its ``n_keep`` best distinct
    placements and the flips of the best, as 3D poses (unscored: ``score`` None).

    Two stages: every view at a few placements on the coarse pyramid level, then the best
    ``n_fine_views`` views (plus the front/rear/mirror alternatives of the best) over a finer
    placement grid on the fine level. ``box`` (work px; default the frame's box): where the
    views are placed (an amodal hypothesis of a truncated vehicle). ``sides`` (left, top,
    right, bottom) open sides of ``box`` (engine.pose.work_frame.open_sides): each view is
    placed by the box's closed sides only (``anchored_layout``)."""
    lib = view_library(tpl.search)
    emc, _, _ = wf.levels[0]
    em, K, tau = wf.fine
    box = wf.box if box is None else box
    placed = place_views(lib, K, box)
    anchor = None
    if sides is not None and any(sides):
        placed, anchor = anchored_layout(lib, K, box, sides)
    layout = placed.norm_uv if anchor is None else anchor[0]
    box_c = tuple(b * 0.5 for b in box)
    sc0, _ = coarse_scores(lib, emc, box_c, JITTER_WIDE, stride=3, layout=layout)
    view0 = sc0.min(1)
    order = np.argsort(view0)
    views = list(order[:n_fine_views])
    a0, e0 = lib.azimuth[order[0]], lib.elevation[order[0]]
    for fa in flip_azimuths(a0):
        near = views_near(lib.azimuth, lib.elevation, fa, e0)
        views.extend(int(v) for v in near)
    views = np.unique(np.asarray(views, np.int64))
    sc, place = coarse_scores(lib, em, box, JITTER_FINE, views=views, layout=layout)
    best_j = sc.argmin(1)
    view_sc = sc[np.arange(len(views)), best_j]
    order = np.argsort(view_sc)
    picks: list[int] = []
    for i in order:
        a, e = lib.azimuth[views[i]], lib.elevation[views[i]]
        if all(angle_diff(a, lib.azimuth[views[p]]) > 20 or abs(e - lib.elevation[views[p]]) > 6 for p in picks):
            picks.append(int(i))
        if len(picks) >= n_keep:
            break
    # The front/rear and mirror alternatives of the best view: the best view near each.
    a0, e0 = lib.azimuth[views[picks[0]]], lib.elevation[views[picks[0]]]
    for fa in flip_azimuths(a0):
        near = views_near(lib.azimuth[views], lib.elevation[views], fa, e0)
        if len(near):
            i = int(near[np.argmin(view_sc[near])])
            if i not in picks:
                picks.append(i)
    out = []
    for i in picks:
        v = int(views[i])
        cu, cv, sz = place[i, best_j[i]]
        if anchor is not None:  # the placement of the box's frame -> the view's own centre and size
            _, off, ratio, S = anchor
            cu, cv, sz = cu + sz * off[v, 0] / S, cv + sz * off[v, 1] / S, sz * ratio[v]
        out.append(
            Candidate(
                tpl,
                placed.pose_for_box(lib, v, (cu, cv), sz, K),
                None,
                float(view_sc[i]),
                v,
                lib.point_idx[v][lib.weight[v] > 0],
            )
        )
    return out


def anchored_layout(lib: ViewLibrary, K, box, sides) -> tuple:
    """Every view placed by the closed sides of a box cut by the image border.

    The box's open sides (left, top, right, bottom; True where the box touches the image
    border) are not the vehicle's edges: a view's size comes from the closed axis (its height
    fills a box open on the left or right, its width one open at the top or bottom; open on
    both axes, the smallest size that covers the box), and it is pushed against the closed
    side of each axis (centred on an axis open on both sides). Returns (PlacedViews re-projected
    at the median anchored size, (layouts in the box's frame (V, P, 2) for ``coarse_scores``,
    view centre - box centre (V, 2) px, view size / box size (V,), box size px)). Worked
    number: box (0, 10, 60, 40) open on the left, a view twice as wide as high (extent
    2 x 1 at size 1): size 40, 80 px wide, its right edge on the box's at 59.5, centre 19.5."""
    x, y, w, h = (float(v) for v in box)
    left, top, right, bottom = (bool(s) for s in sides)
    S = math.sqrt(max(w * h, 1.0))
    placed = place_views(lib, K, box)
    for _ in range(2):  # sizes from the layouts, then the layouts re-projected at those sizes
        pts = np.where(lib.weight[..., None] > 0, placed.norm_uv, np.nan)
        ext = np.maximum(np.nanmax(pts, axis=1) - np.nanmin(pts, axis=1), 1e-3)  # (V, 2) per unit size
        sx, sy = w / ext[:, 0], h / ext[:, 1]
        x_open, y_open = left or right, top or bottom
        size = sy if x_open and not y_open else sx if y_open and not x_open else np.maximum(sx, sy)
        m = float(np.median(size))
        placed = place_views(lib, K, (x + w / 2 - m / 2, y + h / 2 - m / 2, m, m))
    cen = np.stack(
        [_anchor(x - 0.5, w, size * ext[:, 0], left, right), _anchor(y - 0.5, h, size * ext[:, 1], top, bottom)], 1
    )
    off = cen - np.array([x + w / 2 - 0.5, y + h / 2 - 0.5])
    ratio = size / S
    layout = (off[:, None, :] / S + ratio[:, None, None] * placed.norm_uv).astype(np.float32)
    return placed, (layout, off, ratio, S)


def _anchor(lo: float, span: float, length: np.ndarray, open_lo: bool, open_hi: bool) -> np.ndarray:
    """Centres of extents ``length`` in [lo, lo + span] pushed against its closed end."""
    if open_lo and not open_hi:
        return lo + span - length / 2
    if open_hi and not open_lo:
        return lo + length / 2
    return np.full_like(length, lo + span / 2)


def placed_views_near(tpl: Template, wf: WorkFrame, azimuths, elevation: float, box) -> list[Candidate]:
    """Per azimuth, the template's best library view within 15 deg of it (and 10 deg of
    ``elevation``; else the nearest view) placed into ``box`` (work px) over the fine jitter
    grid, as an unscored Candidate."""
    lib = view_library(tpl.search)
    em, K, _ = wf.fine
    placed = place_views(lib, K, box)
    out = []
    for fa in azimuths:
        near = views_near(lib.azimuth, lib.elevation, fa, elevation)
        if not len(near):
            gap = angle_diff_many(lib.azimuth, fa) + np.abs(lib.elevation - elevation)
            near = np.array([int(np.argmin(gap))])
        sc, place = coarse_scores(lib, em, box, JITTER_FINE, views=near, layout=placed.norm_uv)
        i, j = np.unravel_index(int(np.argmin(sc)), sc.shape)
        cu, cv, sz = place[i, j]
        v = int(near[i])
        out.append(
            Candidate(
                tpl,
                placed.pose_for_box(lib, v, (cu, cv), sz, K),
                None,
                float(sc[i, j]),
                v,
                lib.point_idx[v][lib.weight[v] > 0],
            )
        )
    return out


def views_near(azimuth: np.ndarray, elevation: np.ndarray, az: float, el: float) -> np.ndarray:
    """Indices of the views within NEAR_AZ_DEG of azimuth ``az`` and NEAR_EL_DEG of ``el``."""
    return np.flatnonzero((angle_diff_many(azimuth, az) <= NEAR_AZ_DEG) & (np.abs(elevation - el) <= NEAR_EL_DEG))


def angle_diff(a: float, b: float) -> float:
    """Distance of two angles on the circle, degrees in [0, 180]."""
    return abs((a - b + 180.0) % 360.0 - 180.0)


def angle_diff_many(a: np.ndarray, b: float) -> np.ndarray:
    """``angle_diff`` of each of ``a`` against ``b``."""
    return np.abs((a - b + 180.0) % 360.0 - 180.0)
