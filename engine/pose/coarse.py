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
    tpl: Template, wf: WorkFrame, n_keep: int = 3, n_fine_views: int = 14, box=None
) -> list[Candidate]:
    """Coarse search of one template in a work frame: its ``n_keep`` best distinct
    placements and the flips of the best, as 3D poses (unscored: ``score`` None).

    Two stages: every view at a few placements on the coarse pyramid level, then the best
    ``n_fine_views`` views (plus the front/rear/mirror alternatives of the best) over a finer
    placement grid on the fine level. ``box`` (work px; default the frame's box): where the
    views are placed (an amodal hypothesis of a truncated vehicle)."""
    lib = view_library(tpl.search)
    emc, _, _ = wf.levels[0]
    em, K, tau = wf.fine
    box = wf.box if box is None else box
    placed = place_views(lib, K, box)
    box_c = tuple(b * 0.5 for b in box)
    sc0, _ = coarse_scores(lib, emc, box_c, JITTER_WIDE, stride=3, layout=placed.norm_uv)
    view0 = sc0.min(1)
    order = np.argsort(view0)
    views = list(order[:n_fine_views])
    a0, e0 = lib.azimuth[order[0]], lib.elevation[order[0]]
    for fa in flip_azimuths(a0):
        near = views_near(lib.azimuth, lib.elevation, fa, e0)
        views.extend(int(v) for v in near)
    views = np.unique(np.asarray(views, np.int64))
    sc, place = coarse_scores(lib, em, box, JITTER_FINE, views=views, layout=placed.norm_uv)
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
        cu, cv, sz = place[i, best_j[i]]
        v = int(views[i])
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
