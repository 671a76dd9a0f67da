"""The colour cue: a fit's body paint in CIELAB (D65) and the CIEDE2000 distance between two.

``paint_of(fit)`` is the paint the contract's ``paint`` shows (engine.photometry.paint holds
the array-level estimate: the body's faces in linear RGB, the windows' clear-coat reflection
taken off, the sunlit side's lightness), read on the comparison scale (``for_comparison``: an
achromatic paint's lightness keeps the order of the readings, where the swatch's tone curve
flattens white and silver together; paint.py, "Two scales"), as a ``Paint`` with a ``reliability`` in [0, 1]: how
far a comparison may trust it. It is the share of ``MIN_BODY_TEXELS`` body faces seen (0 when
nothing of the body was seen), times ``NO_WINDOW_TRUST`` when no window was seen to measure the
reflection, times ``NIR_TRUST`` for a one-channel fit (lightness only), times
``0.5 + 0.5 * confidence`` of the fit's pose (a template off the car reads its faces from the
wrong pixels: on the three development sets the share within ΔE2000 15 of the true paint is
52 % at confidence < 0.5, 44 % at 0.5-0.8, 62 % at 0.8-0.95, 72 % above). It is computed once per fit
(memoised in ``fit._cache["paint"]``). ``colour_distance(a, b)`` is ΔE2000 between two paints,
NaN when either is unknown. One-channel (NIR) fits carry lightness only (a* = b* = 0).

Worked number: white (sRGB 1, 1, 1) is Lab (100, 0, 0), mid grey (0.5, 0.5, 0.5) is
(53.39, 0, 0), and their ΔE2000 is 33.4 (a lightness difference of 46.6 weighted by S_L).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.photometry.paint import colour_name, paint_estimate, srgb_to_lab

MIN_BODY_TEXELS = 20  # body faces seen for full reliability
NO_WINDOW_TRUST = 0.6  # no window seen: the clear-coat reflection stays in (dark paints read lighter)
NIR_TRUST = 0.5  # one channel: lightness only
# The lightness factor for comparing two fits' paints: lightness is the least stable part of a
# paint seen in two images (lit side vs shadowed side), so its differences count half, as the
# CIE's parametric factor kL = 2 does for textured samples. Chosen on apollo-dev/galleries (AUC
# of ΔE as a same/different score 0.909 at kL = 1, 0.922 at 1.5 and at 2, 0.913 at 3), judged on
# cycles-dev/galleries (0.870 -> 0.898) and apollo-dev/traffic (0.799 -> 0.799).
CUE_KL = 2.0


@dataclass(frozen=True)
class Paint:
    """A body paint: ``lab`` (3,) CIELAB D65 (NaN when nothing was seen; a* = b* = 0 for one
    channel), ``srgb`` (3,) 0-1, ``name`` (engine.photometry.paint.colour_name; None when
    unknown), ``reliability`` 0-1, ``channels`` of the image (3 visible, 1 nir)."""

    lab: np.ndarray
    srgb: np.ndarray
    name: str | None
    reliability: float
    channels: int = 3

    @property
    def known(self) -> bool:
        return bool(np.isfinite(self.lab).all())


UNKNOWN = Paint(np.full(3, np.nan), np.full(3, np.nan), None, 0.0)


def delta_e2000(lab1, lab2, kL: float = 1.0) -> np.ndarray:
    """CIEDE2000 colour difference (Sharma, Wu & Dalal 2005), kC = kH = 1 and the lightness
    factor ``kL`` (1: the standard ΔE00; ``CUE_KL`` for the cue), over the last axis (broadcast).
    Sharma's pair 1: (50, 2.6772, -79.7751) vs (50, 0, -82.7485) -> 2.0425."""
    L1, a1, b1 = np.moveaxis(np.asarray(lab1, np.float64), -1, 0)
    L2, a2, b2 = np.moveaxis(np.asarray(lab2, np.float64), -1, 0)
    Cbar = (np.hypot(a1, b1) + np.hypot(a2, b2)) / 2
    G = 0.5 * (1 - np.sqrt(Cbar**7 / (Cbar**7 + 25.0**7)))
    a1p, a2p = (1 + G) * a1, (1 + G) * a2
    C1p, C2p = np.hypot(a1p, b1), np.hypot(a2p, b2)
    h1p = np.degrees(np.arctan2(b1, a1p)) % 360
    h2p = np.degrees(np.arctan2(b2, a2p)) % 360
    dLp, dCp = L2 - L1, C2p - C1p
    dh = h2p - h1p
    dh = np.where(C1p * C2p == 0, 0, np.where(dh > 180, dh - 360, np.where(dh < -180, dh + 360, dh)))
    dHp = 2 * np.sqrt(C1p * C2p) * np.sin(np.radians(dh / 2))
    Lbp, Cbp = (L1 + L2) / 2, (C1p + C2p) / 2
    hsum = h1p + h2p
    wrapped = np.where(hsum < 360, (hsum + 360) / 2, (hsum - 360) / 2)
    hbp = np.where(C1p * C2p == 0, hsum, np.where(np.abs(h1p - h2p) <= 180, hsum / 2, wrapped))
    T = (
        1
        - 0.17 * np.cos(np.radians(hbp - 30))
        + 0.24 * np.cos(np.radians(2 * hbp))
        + 0.32 * np.cos(np.radians(3 * hbp + 6))
        - 0.20 * np.cos(np.radians(4 * hbp - 63))
    )
    dtheta = 30 * np.exp(-(((hbp - 275) / 25) ** 2))
    Rc = 2 * np.sqrt(Cbp**7 / (Cbp**7 + 25.0**7))
    Sl = kL * (1 + 0.015 * (Lbp - 50) ** 2 / np.sqrt(20 + (Lbp - 50) ** 2))
    Sc, Sh = 1 + 0.045 * Cbp, 1 + 0.015 * Cbp * T
    Rt = -np.sin(np.radians(2 * dtheta)) * Rc
    return np.sqrt((dLp / Sl) ** 2 + (dCp / Sc) ** 2 + (dHp / Sh) ** 2 + Rt * (dCp / Sc) * (dHp / Sh))


def paint_of(fit) -> Paint:
    """The fit's body paint (module docstring), computed once and kept in ``fit._cache``."""
    got = fit._cache.get("paint")
    if got is not None:
        return got
    rgb, n_body, has_window = paint_estimate(
        fit.raw_texels, fit.raw_count, fit.template.render.face_parts, for_comparison=True
    )
    rgb = np.asarray(rgb, np.float64)
    if not np.isfinite(rgb).all():
        paint = UNKNOWN
    else:
        srgb = np.repeat(rgb, 3) if rgb.size == 1 else rgb
        lab = srgb_to_lab(srgb)
        if rgb.size == 1:
            lab[1:] = 0.0
        rel = min(1.0, n_body / MIN_BODY_TEXELS)
        rel *= (1.0 if has_window else NO_WINDOW_TRUST) * (NIR_TRUST if rgb.size == 1 else 1.0)
        conf = 1.0 if fit.confidence is None else float(np.clip(fit.confidence, 0.0, 1.0))
        rel *= 0.5 + 0.5 * conf
        paint = Paint(lab, srgb, colour_name(lab), float(rel), int(rgb.size))
    fit._cache["paint"] = paint
    return paint


def colour_distance(paint_a: Paint, paint_b: Paint, kL: float = 1.0) -> float:
    """ΔE2000 between two paints (``kL`` as in ``delta_e2000``; ``CUE_KL`` separates same from
    different vehicles better); NaN when either is unknown or the two were seen in different
    spectra (a NIR grey says nothing about a visible colour). Worked: white vs mid grey 33.4
    (16.7 at kL = 2)."""
    if not (paint_a.known and paint_b.known) or paint_a.channels != paint_b.channels:
        return math.nan
    return float(delta_e2000(paint_a.lab, paint_b.lab, kL))
