"""The paint as a person sees it: the swatch colour of a fit (the contract's ``paint``).

``albedo`` is the reflectance the lighting fit divides out, on a scale the light can trade
against (twice the albedo under half the light renders the same image), so drawn as a colour
it can be far too dark or light (a white car's albedo 0.35 drew a dark grey swatch). ``paint``
is the body as photographed instead: the body texels' colours (``raw_texels`` of the faces
labelled body, no windows, wheels or lights), with the sunlit side taken
(the samples between the 50th and the 90th percentile of brightness: neither the shadowed side
nor the specular glints), white-balanced by the fitted light's colour (the SH DC term per
channel, scaled to keep the brightness) so a yellowish sun does not tint a white car. sRGB in
[0, 1], as the image was; one channel (NIR) gives one value.
"""

from __future__ import annotations

import numpy as np

from engine.core.mesh import PART_BODY

LIT_QUANTILES = (50.0, 90.0)  # brightness band of the body texels that stand for the paint
MAX_WHITE_BALANCE = 1.25  # a channel's light is never taken as more than 25 % off the mean


def paint_colour(raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray, sh: np.ndarray) -> list[float]:
    """The swatch colour (see module docstring) from a fit's per-face raw colours."""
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
