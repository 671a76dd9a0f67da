"""Front or rear: the pose search's winner against its turned-round twin, and how sure it is.

Edges cannot tell azimuth ``a`` from its twins ``a + 180`` and (a mirror at low elevation)
``180 - a`` on a box-like vehicle: the outline is the same. ``engine.pose.choice`` keeps
the best pose of the other end (``turned_twin``) to the end of the search, refined on the
fine level as the winner was, and ``decide`` says how likely the winner is the right end:

    p = 1 / (1 + exp(-(A + B ln(min(max(twin_cost / win_cost, 1/3), 3)))))

with the two choice costs (edges x shading x camera priors, ``engine.pose.choice``; no twin
searched: the cap 3). Fitted by maximum likelihood on cycles-dev/galleries (manifest boxes
and five jittered boxes per image, 240 fits, 69 % not turned round: azimuth error under 90
deg) and judged on apollo-dev/pose (240 fits) and vehicle-rear + KITTI (9):
``python -m bench.bench_front_rear``. On apollo-dev stated 0.62 was right 0.85 of the time
(60 fits), 0.80 -> 0.99 (140), 0.94 -> 0.97 (37): cautious there, where the costs are
surer than on cycles-dev's toys. Worked number: costs 2.0 and 2.2 give z = 0.062 + 5.58 ln
1.1 = 0.594, p = 0.64; a twin 1.5x behind, z = 2.325, p = 0.91.

Measured on the same fits, the lamp and end cues below did not beat the costs, so they are
not in ``p`` and the winner is never turned round on them: ``end_features`` gives, per
pose, front-minus-rear statistics of the vehicle's *ends* as the pose places them
(``engine.pose.appearance.end_zones``, the faces within 0.35 m of the front / rear), each
a zone's value minus the whole vehicle's (a zone out of sight counts 0; the twin, which
swaps the zones over the same pixels, gets about the opposite sign):

* ``red``: mean redness ``(R - max(G, B)) / (R + 0.05)`` clamped at 0;
* ``deep``: share of deep saturated red pixels (redness above DEEP_RED, darker than the
  vehicle's upper quartile of grey): tail lamps;
* ``bright``: share brighter than the vehicle's 90th percentile of grey with little colour
  (head lamps, chrome, plates); ``dark``: share darker than half the median grey (grille);
* ``red_hi`` / ``white_hi``: the zones' 90th percentiles of redness / of achromatic grey.

Which way the twin's minus the winner's feature points, where the two disagree by more than
0.02 (winner or twin within 30 deg, the other over 90 off; apollo-dev / cycles-dev, boxes and
jittered boxes): ``deep`` agreed with the truth in 0.87 of 101 / 0.80 of 50 pairs, ``red``
0.83 / 0.72, ``red_hi`` 0.79 / 0.60, ``bright`` and ``white_hi`` 0.40-0.49 (number plates at
both ends), ``dark`` 0.32 / 0.58 (the same cues on the lower end zones only - below half the
height, no glass - and a grille-texture term did no better: dark 0.36 / 0.49, texture 0.45
/ 0.55). But the costs agree in 0.96 of 201 / 0.74 of 159, and fitted on cycles-dev beside
the cost ratio the lamp cues took weights of the wrong sign (``red`` -2.1, ``deep`` -1.1:
where the costs are unsure, lamps mislead as often), and turning fits round at p < 0.5 with
them lost apollo-dev fits (223 of 240 within 20 deg -> 214 with ``red``, 211 with
``deep``); log loss on apollo-dev 0.294 costs alone, 0.316 / 0.318 with them. (ApolloCar3D's
CAD cars carry one paint over lamps and body alike, and the toys of cycles-dev have
lamp-coloured patches: neither set shows real tail lamps.) Nor did a second template's own
verdict (its best pose at each end): where the winner or its twin was right, the runner-up
template's ratio pointed to the other end in 14 of 69 boxed fits, 5 of them rightly.
Turning the winner round at p < 0.5 on the costs alone (its twin came out cheaper once
refined) changed 2 of 489 fits (cycles-dev jittered boxes, 102 -> 104 within 20 deg, none
turned round less); the winner stays and p says how sure it is.

The image is judged in a crop around the projected vehicle (grown by 10 %), at most
MAX_SIDE px across: a 40 px car in a large photo keeps its own pixels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template

from .appearance import end_zones

__all__ = ["FEATURES", "end_features", "decide", "front_rear_json", "front_rear_view"]

MAX_SIDE = 160
MIN_ZONE_PX = 8
DEEP_RED = 0.45
HI_QUANTILE = 0.9
POSE_KEYS = ("ends", "lamps")  # end_features' pose-level entries beside FEATURES
LAMP_OVER_PAINT = 0.15
FEATURES = ("red", "deep", "bright", "dark", "red_hi", "white_hi")
# ``decide``'s logistic (fitted on cycles-dev, module docstring); the cost ratio is capped at
# MAX_RATIO either way.
A, B = 0.062, 5.58
MAX_RATIO = 3.0
FRONT_DEG, REAR_DEG = 60.0, 120.0  # |azimuth| at most FRONT_DEG: front view; at least REAR_DEG: rear


def front_rear_view(azimuth_deg: float) -> str:
    """``front`` for |a| <= 60 deg, ``rear`` for |a| >= 120, else ``side`` (a wrapped to
    (-180, 180]; 0 = camera in front). Worked numbers: 30 front, -150 rear, 100 side."""
    a = abs((float(azimuth_deg) + 180.0) % 360.0 - 180.0)
    return "front" if a <= FRONT_DEG else "rear" if a >= REAR_DEG else "side"


def front_rear_json(front_rear: dict | None, pose: Pose) -> dict:
    """The contract's ``front_rear`` of a fit: ``{"view": front|rear|side, "p": float}``; a fit
    stored before it existed gets its pose's view with p None (nothing was decided)."""
    if front_rear and front_rear.get("view") in ("front", "rear", "side"):
        p = front_rear.get("p")
        return {"view": str(front_rear["view"]), "p": None if p is None else float(p)}
    return {"view": front_rear_view(pose.azimuth_deg), "p": None}


def _crop(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics):
    """The image cut to the projected vehicle grown by 10 % and scaled to at most MAX_SIDE,
    with the intrinsics that go with it (None when the vehicle is out of sight)."""
    from .model_edges import project_points

    uv, z = project_points(template.search.vertices, pose.R, pose.t, K)
    uv = uv[z > 0]
    if len(uv) == 0:
        return None
    H, W = image.shape[:2]
    lo, hi = uv.min(0), uv.max(0)
    g = 0.1 * (hi - lo)
    x0, y0 = int(max(0, math.floor(lo[0] - g[0]))), int(max(0, math.floor(lo[1] - g[1])))
    x1, y1 = int(min(W, math.ceil(hi[0] + g[0]))), int(min(H, math.ceil(hi[1] + g[1])))
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    crop = np.ascontiguousarray(image[y0:y1, x0:x1], np.float32)
    s = min(1.0, MAX_SIDE / max(x1 - x0, y1 - y0))
    Kc = Intrinsics(K.fx, K.fy, K.cx - x0, K.cy - y0, x1 - x0, y1 - y0)
    if s < 1.0:
        Kc = Kc.scaled(s)
        crop = cv2.resize(crop, (Kc.width, Kc.height), interpolation=cv2.INTER_AREA)
    return crop, Kc


def end_features(image: np.ndarray, template: Template, pose: Pose, K: Intrinsics) -> dict[str, float]:
    """Front-minus-rear end statistics of ``template`` at ``pose`` over ``image`` (engine
    float (H, W, 3) sRGB in [0, 1]), each zone's value minus the whole vehicle's (module
    docstring); all 0 for a grey image or a vehicle too small to judge."""
    zero = dict.fromkeys(FEATURES + POSE_KEYS, 0.0)
    if image.ndim != 3 or image.shape[2] != 3:
        return zero
    got = _crop(image, template, pose, K)
    if got is None:
        return zero
    img, Kc = got
    from engine.render.renderer import get_renderer

    g = get_renderer().render(template.search, pose, Kc)
    hit = g.tri >= 0
    if hit.sum() < 4 * MIN_ZONE_PX:
        return zero
    zone = np.zeros(g.tri.shape, np.int8)
    zone[hit] = end_zones(template.search)[g.tri[hit]]
    grey = img.mean(-1)
    red = np.maximum((img[..., 0] - np.maximum(img[..., 1], img[..., 2])) / (img[..., 0] + 0.05), 0.0)
    chroma = img.max(-1) - img.min(-1)
    gv = grey[hit]
    q25, q50, q75, q90 = np.quantile(gv, [0.25, 0.5, 0.75, 0.9])
    white = np.where(chroma < 0.15, grey, 0.0) / max(float(q50), 1e-3)
    stats = {
        "red": (red, None),
        "deep": (((red > DEEP_RED) & (grey < q75)).astype(np.float32), None),
        "bright": (((grey >= q90) & (chroma < 0.15)).astype(np.float32), None),
        "dark": ((grey < 0.5 * q50).astype(np.float32), None),
        "red_hi": (red, HI_QUANTILE),
        "white_hi": (white, HI_QUANTILE),
    }
    out = {}
    for k, (v, q) in stats.items():
        ref = float(v[hit].mean() if q is None else np.quantile(v[hit], q))
        f = 0.0
        for sgn in (1, -1):
            m = zone == sgn
            if m.sum() >= MIN_ZONE_PX:
                f += sgn * (float(v[m].mean() if q is None else np.quantile(v[m], q)) - ref)
        out[k] = f
    # Pose-level: the front's minus the rear's share of the vehicle's pixels, and the image's
    # share of lamp-red pixels over the vehicle (redder than the paint's upper quartile by
    # LAMP_OVER_PAINT, at least DEEP_RED: red paint is no lamp).
    n = float(hit.sum())
    out["ends"] = float(((zone == 1).sum() - (zone == -1).sum()) / n)
    q_paint = float(np.quantile(red[hit], 0.75))
    out["lamps"] = float(((red > max(DEEP_RED, q_paint + LAMP_OVER_PAINT)) & hit).sum() / n)
    return out


def twin_z(win_cost: float, twin_cost: float) -> float:
    """The logistic's argument ``A + B ln(min(max(twin_cost / win_cost, 1/3), 3))`` (no twin:
    the cap, 3): positive when the winner is more likely the right end."""
    ratio = twin_cost / win_cost if math.isfinite(twin_cost) and win_cost > 0 else MAX_RATIO
    return A + B * math.log(min(max(ratio, 1.0 / MAX_RATIO), MAX_RATIO))


def decide(win_cost: float, twin_cost: float) -> float:
    """The probability that the winner (choice cost ``win_cost``) is not turned round against
    the best pose of its other end (``twin_cost``, inf when none was searched): the winner is
    kept whatever it is (turning it round on this evidence lost fits: module docstring)."""
    if not math.isfinite(win_cost) or win_cost <= 0:
        return 0.5
    return float(1.0 / (1.0 + math.exp(-twin_z(win_cost, twin_cost))))
