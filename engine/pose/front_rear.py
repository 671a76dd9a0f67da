"""Front or rear: the pose search's winner against its turned-round twin, and how sure it is.

Edges cannot tell azimuth ``a`` from its twins ``a + 180`` and (a mirror at low elevation)
``180 - a`` on a box-like vehicle: the outline is the same. ``engine.pose.choice`` keeps
the best pose of the other end (``turned_twin``) to the end of the search, refined on the
fine level as the winner was, and ``decide`` weighs the two:

    p = 1 / (1 + exp(-(A + B ln(min(max(twin_cost / win_cost, 1/3), 3)) + C lamp)))

with the two choice costs (edges x shading x camera priors, ``engine.pose.choice``; no twin
searched: the cap 3) and the lamp cue ``lamp_ends``: where the image shows lamp-red pixels
on the vehicle (redder than its paint, ``lamps``), the pose that shows more of its rear
(``ends``) is the likelier (on red paint only the ``lit`` lamp pixels count, weighted
C_RED / C: ``lamp_ends``). p is the probability that the winner is the right end; below
0.5 the search turns the winner round (and says 1 - p). Fitted by maximum likelihood on
cycles-dev/galleries (manifest boxes and five jittered boxes per image, 240 fits; label:
azimuth error under 90 deg) and judged on apollo-dev/pose (240 fits), vehicle-rear (6) and
KITTI (3): ``python -m bench.bench_front_rear``. The lamp cue's sign agreed with the truth in
every pair where it spoke (|cue| > 0.02, winner or twin right and the other over 90 off: 37
cycles-dev, 51 apollo-dev, 5 vehicle-rear, 2 KITTI). Turning round at p < 0.5 (judged sets,
before -> after, within 20 deg / turned round / others): apollo-dev boxes 39/0/1 -> 39/0/1,
jittered boxes 184/9/7 -> 185/9/6, vehicle-rear 4/0/2 -> 5/0/1 (a rear view fitted as a
front view), KITTI 1/1/1 -> 2/0/1; on cycles-dev itself jittered 102/50/48 -> 107/45/48,
boxes 24/8/8 -> 23/8/9. Calibration of the p the fit reports (judged sets, after the turn,
249 fits, 95 % right): stated 0.62 -> right 0.85 (74 fits), 0.79 -> 1.00 (118), 0.93 ->
0.96 (24), 0.99 -> 1.00 (33): cautious where the edges are surer than on the toys it was
fitted on. Worked number: costs 2.0 and 2.2, no lamps: z = 0.094 + 4.258 ln 1.1 = 0.500,
p = 0.62; the same with the lamp cue -0.5 (the twin shows the rear where lamps are): z =
-2.353, p = 0.087, turned round (p 0.91).

Red paint (upper-quartile redness above RED_BODY): its shadows are as deep a red as a lamp,
so the lamp share there counts only ``lit`` pixels, at least as bright as the vehicle's
median value (max of R, G, B) and more saturated than its upper quartile of (max - min) /
max; C_RED = 1.947 fitted on cycles-dev's 30 red-paint fits with A, B, C held
(``bench_front_rear``, whose docstring has the measurements). On apollo-dev q22 (maroon SUV,
front view) the lamp-red pixels lie at value 0.16 against the median 0.27 and none is lit;
q23 / q38's tail lamps keep 0.3-0.8 % of the pixels lit. The whole fit (``bench_real_fit``,
every set, box / jitter / no box, before -> after, within 20 / turned round / others):
apollo-dev/pose jittered 185/9/6 -> 191/3/6 (spread 5.9 -> 5.5 deg), apollo-dev/galleries no
box 47/1/2 -> 48/0/2, cycles-dev (fitted on) boxes 23/8/9 -> 24/7/9, jittered 108/44/48 ->
111/40/49, every other row unchanged; the front_rear calibration over the held-out sets (549
fits) right 0.974 -> 0.985; synthetic ``bench_fit --n 100 --no-locate`` template 96 %,
azimuth within 15 deg 96 % before and after.

``end_features`` gives, per pose, ``ends`` (front minus rear share of the vehicle's pixels,
``engine.pose.appearance.end_zones``: the faces within 0.35 m of the front / rear),
``lamps`` (share of pixels redder than DEEP_RED and than the paint's upper quartile by
LAMP_OVER_PAINT), ``lit`` (those as bright as the median and more saturated than the upper
quartile, the lamps on red paint) and ``paint`` (that quartile; above RED_BODY only ``lit``
counts), and
front-minus-rear statistics of the ends as the pose places them, each a zone's value minus
the whole vehicle's (a zone out of sight counts 0; the twin, which swaps the zones over the
same pixels, gets about the opposite sign). Those were measured and are not in ``p``:

* ``red``: mean redness ``(R - max(G, B)) / (R + 0.05)`` clamped at 0;
* ``deep``: share of deep saturated red pixels (redness above DEEP_RED, darker than the
  vehicle's upper quartile of grey): tail lamps;
* ``bright``: share brighter than the vehicle's 90th percentile of grey with little colour
  (head lamps, chrome, plates); ``dark``: share darker than half the median grey (grille);
* ``red_hi`` / ``white_hi``: the zones' 90th percentiles of redness / of achromatic grey.

Which way the twin's minus the winner's feature points (pairs as above; apollo-dev /
cycles-dev): ``deep`` agreed with the truth in 0.87 of 101 / 0.80 of 50 pairs, ``red`` 0.83 /
0.72, ``red_hi`` 0.79 / 0.60, ``bright`` and ``white_hi`` 0.40-0.49 (number plates at both
ends), ``dark`` 0.32 / 0.58 (the same cues on the lower end zones only - below half the
height, no glass - and a grille-texture term did no better: dark 0.36 / 0.49, texture 0.45
/ 0.55). Fitted on cycles-dev beside the cost ratio, ``red`` and ``deep`` took weights of
the wrong sign (-2.1, -1.1) and turning round with them lost apollo-dev fits (jittered and
plain boxes, 223 of 240 within 20 deg -> 214 / 211): shadowed red paint passes for lamps.
Nor did a second template's own verdict (its best pose at each end) help: where the winner
or its twin was right, the runner-up template's ratio pointed to the other end in 14 of 69
boxed fits, 5 of them rightly.

The image is judged in a crop around the projected vehicle (grown by 10 %), at most
MAX_SIDE px across: a 40 px car in a large photo keeps its own pixels.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from engine.core.camera import Intrinsics, Pose
from engine.core.mesh import Template

from .appearance import RED_BODY, end_zones

__all__ = ["FEATURES", "end_features", "decide", "front_rear_json", "front_rear_view", "lamp_ends"]

MAX_SIDE = 160
MIN_ZONE_PX = 8
DEEP_RED = 0.45
HI_QUANTILE = 0.9
POSE_KEYS = ("ends", "lamps", "lit", "paint")  # end_features' pose-level entries beside FEATURES
LAMP_OVER_PAINT = 0.15
FEATURES = ("red", "deep", "bright", "dark", "red_hi", "white_hi")
# ``decide``'s logistic (fitted on cycles-dev, module docstring); the cost ratio is capped at
# MAX_RATIO either way.
A, B, C = 0.094, 4.258, 5.706
C_RED = 1.947  # the lamp cue's weight on red paint (``lit`` lamps), fitted on cycles-dev's red rows beside A, B, C
LAMP_SHARE = 0.02  # lamp-red share of the vehicle's pixels at which the lamp cue is tanh(1) = 0.76 strong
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
    val = img.max(-1)  # HSV value: ``chroma`` here, ``lit`` below
    chroma = val - img.min(-1)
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
    lamp = (red > max(DEEP_RED, q_paint + LAMP_OVER_PAINT)) & hit
    out["lamps"] = float(lamp.sum() / n)
    # ``lit``: those lamp-red pixels at least as bright as the vehicle's median value (max of
    # R, G, B) and more saturated than its upper quartile: a lamp, not a shadow on dark red.
    sat = chroma / np.maximum(val, 1e-3)
    lit = lamp & (val >= float(np.median(val[hit]))) & (sat > float(np.quantile(sat[hit], 0.75)))
    out["lit"] = float(lit.sum() / n)
    out["paint"] = q_paint
    return out


def lamp_ends(f_win: dict, f_twin: dict) -> float:
    """The lamp cue of the decision: ``tanh(L / LAMP_SHARE) * (ends(twin) - ends(win))``,
    L the mean lamp-red share of the two poses' vehicle pixels and ``ends`` a pose's front
    minus rear share (``end_features``): where the image has lamp-red pixels, the pose that
    shows more of its rear is favoured. Positive: the winner shows more rear. Worked number:
    lamps on 4 % of the pixels (tanh 2 = 0.96), winner ends -0.8 (a rear view), twin +0.8:
    0.96 * 1.6 = 1.54. On paint whose upper-quartile redness is above RED_BODY (0.2, as the
    lamp term of ``engine.pose.appearance``: red, maroon, orange) its shadows are as deep a red
    as a lamp (apollo-dev q22, a maroon SUV's front, read as tail lamps on 2.4 % of its pixels,
    at value 0.16 against the paint's median 0.27), so L counts only the ``lit`` lamp pixels
    (as bright as the paint's median and more saturated than its upper quartile: q22 0 %) and
    the cue is weighted C_RED / C (0.34). Worked number: red paint, lit lamps on 0.5 % (tanh
    0.25 = 0.245), winner ends +0.6, twin -0.8: 0.245 * -1.4 * 0.34 = -0.117."""
    ends = f_twin.get("ends", 0.0) - f_win.get("ends", 0.0)
    if max(f_win.get("paint", 0.0), f_twin.get("paint", 0.0)) > RED_BODY:
        L = 0.5 * (f_win.get("lit", 0.0) + f_twin.get("lit", 0.0))
        return float(C_RED / C * math.tanh(L / LAMP_SHARE) * ends)
    L = 0.5 * (f_win.get("lamps", 0.0) + f_twin.get("lamps", 0.0))
    return float(math.tanh(L / LAMP_SHARE) * ends)


def twin_z(win_cost: float, twin_cost: float, lamp: float = 0.0) -> float:
    """The logistic's argument ``A + B ln(min(max(twin_cost / win_cost, 1/3), 3)) + C lamp``
    (no twin: the cap, 3; ``lamp``: ``lamp_ends``): positive when the winner is more likely
    the right end."""
    ratio = twin_cost / win_cost if math.isfinite(twin_cost) and win_cost > 0 else MAX_RATIO
    return A + B * math.log(min(max(ratio, 1.0 / MAX_RATIO), MAX_RATIO)) + C * lamp


def decide(win_cost: float, twin_cost: float, lamp: float = 0.0) -> float:
    """The probability that the winner (choice cost ``win_cost``) is the right end against the
    best pose of its other end (``twin_cost``, inf when none was searched; ``lamp`` the
    ``lamp_ends`` cue of the two); below 0.5 the search turns the winner round."""
    if not math.isfinite(win_cost) or win_cost <= 0:
        return 0.5
    return float(1.0 / (1.0 + math.exp(-twin_z(win_cost, twin_cost, lamp))))
