"""The grille cue of ``bench.bench_front_rear`` (measured there, not in the decision): per end
face of a pose, the share of dark pixels in the band where a front has its grille and a rear
its bumper and boot lid (``grille_shares``), and the cue between a pose and its twin
(``grille_ends``). What it did is in ``bench.bench_front_rear``'s docstring.
"""

from __future__ import annotations

import numpy as np

from engine.core.camera import Intrinsics
from engine.pose.appearance import END_ZONE_M
from engine.pose.front_rear import _crop

# The grille cue (measured, not in the decision: ``grille_shares``, ``grille_ends``).
GRILLE_Z = (0.15, 0.5)  # the band's height, share of the mesh's (set before any fit; BANDS fitted later)
GRILLE_HALF_WIDTH = 0.45  # ... within this share of its half-width of the centre line
GRILLE_DARK = 0.5  # a band pixel is dark under this x the vehicle's median value (max of R, G, B)
MIN_GRILLE_PX = 20  # an end's band with fewer pixels (in the <= 160 px crop) is unseen
UNSEEN = -1.0
SIGN_SHARE = 0.05  # the share the sign-agreement table uses (what fit_grille gives on galleries)
SHARES = (0.0, 0.05, 0.1, 0.15, 0.2, 0.25)  # the band's dark share between a rear and a front, tried
BANDS = ((0.15, 0.5), (0.25, 0.5), (0.35, 0.5), (0.35, 0.6), (0.4, 0.55), (0.45, 0.6), (0.35, 0.7))  # GRILLE_Z tried
MIN_PXS = (0.0, 1000.0, 2000.0, 4000.0, 8000.0)  # the vehicle's area in caller px under which the cue is off, tried


def grille_shares(img: np.ndarray, template, pose, K: Intrinsics, band=GRILLE_Z) -> tuple[float, float, float]:
    """(front, rear, px) of ``template`` at ``pose`` over ``img``: per end face as the pose
    places it, the share of its *grille band*'s pixels darker than GRILLE_DARK x the vehicle's
    median value (UNSEEN under MIN_GRILLE_PX pixels), and the vehicle's area in caller px.
    The band is where a front has its grille and air intake between the head lamps and a
    rear its bumper and boot lid: within END_ZONE_M of that end, ``band`` of the search mesh's
    height, within GRILLE_HALF_WIDTH of its half-width of the centre line (each pixel's
    vehicle-frame point back-projected from the render's depth, ``X = R^T (z K^-1 [u v 1] - t)``),
    judged in ``engine.pose.front_rear``'s crop (at most 160 px)."""
    from engine.render.renderer import get_renderer

    got = _crop(img, template, pose, K) if img.ndim == 3 and img.shape[2] == 3 else None
    if got is None:
        return UNSEEN, UNSEEN, 0.0
    im, Kc = got
    g = get_renderer().render(template.search, pose, Kc)
    hit = g.tri >= 0
    if hit.sum() < 4 * MIN_GRILLE_PX:
        return UNSEEN, UNSEEN, 0.0
    v, u = np.mgrid[0 : hit.shape[0], 0 : hit.shape[1]]
    z = np.where(hit, g.depth, 0.0)
    P = (np.stack([(u - Kc.cx) / Kc.fx * z, (v - Kc.cy) / Kc.fy * z, z], -1) - pose.t) @ pose.R
    V = template.search.vertices
    lo, hi = V.min(0), V.max(0)
    height = (P[..., 2] - lo[2]) / max(hi[2] - lo[2], 1e-6)
    m = hit & (height > band[0]) & (height < band[1])
    m &= np.abs(P[..., 1]) < GRILLE_HALF_WIDTH * max(np.abs(V[:, 1]).max(), 1e-6)
    val = im.max(-1)
    dark = val < GRILLE_DARK * float(np.median(val[hit]))
    ends = [m & (P[..., 0] > hi[0] - END_ZONE_M), m & (P[..., 0] < lo[0] + END_ZONE_M)]
    f, r = (float(dark[e].mean()) if e.sum() >= MIN_GRILLE_PX else UNSEEN for e in ends)
    return f, r, float(hit.sum() * (K.fx / Kc.fx) ** 2)


def grille_ends(g_win, g_twin, share: float, min_px: float = 0.0) -> float:
    """``s(win) - s(twin)``, ``s = (front - share) + (share - rear)`` over the ends a pose
    shows (``grille_shares``; an unseen end adds 0): a front view should show a dark band, a
    rear view a band of paint, plate and bumper. Positive: the winner is the more consistent;
    0 for a vehicle under ``min_px``. Worked number: a rear view square-on, its band 2 % dark,
    share 0.1: the pose calling it the rear scores 0.08, the twin calling it the front -0.08,
    cue 0.16."""
    if g_twin is None or 0.5 * (g_win[2] + g_twin[2]) < min_px:
        return 0.0

    def s(g):
        return (0.0 if g[0] == UNSEEN else g[0] - share) + (0.0 if g[1] == UNSEEN else share - g[1])

    return float(s(g_win) - s(g_twin))


def grille_column(rr: list[dict], share: float, min_px: float = 0.0) -> np.ndarray:
    return np.array([grille_ends(r["g_win"], r.get("g_twin"), share, min_px) for r in rr])
