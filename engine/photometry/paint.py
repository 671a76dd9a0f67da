"""The paint as a person sees it: the contract's ``paint`` = ``{"lab": [L*, a*, b*], "name": str}``
(CIELAB under D65, L* 0-100, and a plain colour name).

``albedo`` is the reflectance the lighting fit divides out, on a scale the light can trade
against (twice the albedo under half the light renders the same image), so drawn as a colour
it can be far too dark or light (a white car's albedo 0.35 drew a dark grey swatch). ``paint``
is the body as photographed instead: the body texels' colours (``raw_texels`` of the faces
labelled body, no windows, wheels or lights), with the sunlit side taken (the samples between
the 50th and the 90th percentile of brightness: neither the shadowed side nor the specular
glints), white-balanced by the fitted light's colour (the SH DC term per channel, scaled to
keep the brightness, at most 25 % a channel) so a yellowish sun does not tint a white car;
that sRGB colour in CIELAB. One channel (NIR) counts as grey. Measured against the true body
colours of apollo-dev and cycles-dev: ``bench/bench_paint_colour.py``.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.mesh import PART_BODY

LIT_QUANTILES = (50.0, 90.0)  # brightness band of the body texels that stand for the paint
MAX_WHITE_BALANCE = 1.25  # a channel's light is never taken as more than 25 % off the mean
_M = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]])
_WHITE = np.array([0.95047, 1.0, 1.08883])


def srgb_to_lab(rgb) -> np.ndarray:
    """sRGB (0-1, ..., 3) -> CIELAB (D65)."""
    c = np.clip(np.asarray(rgb, np.float64), 0, 1)
    lin = np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)
    xyz = lin @ _M.T / _WHITE
    f = np.where(xyz > (6 / 29) ** 3, np.cbrt(xyz), xyz / (3 * (6 / 29) ** 2) + 4 / 29)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


def colour_name(lab) -> str:
    """A plain name for a CIELAB colour: greys by lightness (chroma under 12), else by hue."""
    L, a, b = (float(v) for v in lab)
    C, h = math.hypot(a, b), math.degrees(math.atan2(b, a)) % 360
    if C < 12:
        return "white" if L >= 80 else "silver" if L >= 58 else "grey" if L >= 18 else "black"
    if h < 40 or h >= 340:
        return "red" if L < 70 else "pink"
    if h < 70:
        return "brown" if L < 50 else "orange"
    if h < 105:
        return "yellow" if L >= 60 else "brown"
    if h < 190:
        return "green"
    if h < 300:
        return "blue"
    return "purple"


def paint_colour(raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray, sh: np.ndarray) -> list[float]:
    """The swatch colour in sRGB 0-1 (see module docstring) from a fit's per-face raw colours."""
    vals = np.asarray(raw_texels, np.float64)
    cnt = np.asarray(raw_count, np.float64)
    C = vals.shape[1]
    ok = (cnt > 0) & np.isfinite(vals).all(axis=1)
    body = ok & (np.asarray(face_parts) == PART_BODY)
    sel = body if body.sum() >= 3 else ok
    if not sel.any():
        return [float("nan")] * C
    v, w = vals[sel], cnt[sel]
    lum = v.mean(axis=1)
    lo, hi = np.percentile(lum, LIT_QUANTILES)
    band = (lum >= lo) & (lum <= hi)
    if band.sum() >= 3:
        v, w = v[band], w[band]
    colour = (v * w[:, None]).sum(axis=0) / w.sum()
    if C == 3:
        dc = np.asarray(sh, np.float64).reshape(C, -1)[:, 0]
        if np.all(dc > 0):
            gain = np.clip(dc / dc.mean(), 1 / MAX_WHITE_BALANCE, MAX_WHITE_BALANCE)
            colour = colour / gain
    return [float(c) for c in np.clip(colour, 0.0, 1.0)]


def paint_json(raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray, sh: np.ndarray) -> dict:
    """The contract's ``paint``: ``{"lab": [L*, a*, b*], "name"}`` (nulls when nothing was seen)."""
    rgb = paint_colour(raw_texels, raw_count, face_parts, sh)
    if not all(math.isfinite(c) for c in rgb):
        return {"lab": [None, None, None], "name": None}
    lab = srgb_to_lab(rgb * 3 if len(rgb) == 1 else rgb)
    return {"lab": [round(float(v), 2) for v in lab], "name": colour_name(lab)}
