"""The paint as a person sees it: the contract's ``paint`` = ``{"lab": [L*, a*, b*], "name": str}``
(CIELAB under D65, L* 0-100, and a plain colour name).

``albedo`` is the reflectance the lighting fit divides out, on a scale the light can trade
against (twice the albedo under half the light renders the same image), so drawn as a colour
it can be far too dark or light (a white car's albedo 0.35 drew a dark grey swatch). ``paint``
is read from the body as photographed instead (``raw_texels``: per-face median image colours,
sRGB, of the faces labelled body; windows, wheels and lights apart), in linear RGB:

1. Clear-coat reflection out (the dichromatic model: a pixel is diffuse body colour plus a
   mirror reflection of the surroundings). The windows are dark glass under the same kind of
   gloss, so what they show is, to first order, that reflection alone: ``SPECULAR_SHARE`` of
   the windows' median linear colour is taken off every body face. A black car, whose body
   shows little but the sky it reflects (L* ~30 as photographed), drops to its dark paint; a
   white car loses a few per cent; a red car loses the bluish sky sheen that greyed it.
2. Achromatic or chromatic: the saturation 1 - min/max of the middle tones' mean colour (step
   4) against ``SATURATION_RAMP`` (0.3-0.6): below 0.3 the paint is read as achromatic (white,
   silver, grey, black), above 0.6 as chromatic, in between the two lightnesses are blended
   linearly. One channel (NIR) has no saturation and is read as chromatic (no NIR set
   was measured).
3. Lightness. Chromatic: the ``LIGHT_QUANTILE`` (80th) weighted percentile of the corrected
   faces' luminance, the sunlit side, stretched above ``GAIN_KNEE`` (0.2, L* 52) by
   ``INCIDENCE_GAIN`` (2.5): Y' = Y + 1.5 (Y - 0.2), which lifts the light paints (yellow,
   light blue) that the lit side shows too dark and leaves the dark ones (red, green, blue,
   which read L* 8-12 too light on apollo-dev) alone. Achromatic: the photographed body spans a
   far narrower range than the greys do (on apollo-dev/galleries a white car's faces read
   L* 56-99, a metallic silver's 40-75: it mirrors the road; a black one's 25-45), and the
   classes' readings overlap (the ``ACHROMATIC_QUANTILE``, 60th, of the corrected faces, in
   L*: black median 19, dark grey 22, grey 31, silver 42-56, white 61-82 on the development
   sets, a white's 10th-90th percentile 45-93). The reading goes through ``ACHROMATIC_TONE``,
   a monotone tone curve in L* (knots linearly interpolated): readings under 20 are a black
   paint's clear coat (-> L* 5 at 20), 30 a grey (-> 40), from 40 on the curve flattens
   (40 -> 72, 50 -> 80, 70 and over -> 92), because a silver and a white read alike there: a
   swatch at L* 80 lies within ΔE2000 8.4 of a white at L* 93 and 6.5 of a silver at 71,
   where a stretch that kept the reading's order sent the silvers that read light to L* 95
   (the comparison scale keeps that stretch: "Two scales" below). The knots were fitted
   on apollo-dev (galleries and traffic, 200 images: a greedy search over the knots for the
   share within ΔE2000 15) and judged on cycles-dev/galleries and apollo-dev/pose. Neither
   curve is a cosine of the sun's incidence: they undo the sky-lit sides, the road a metallic
   paint mirrors and the background faces of a template that sits a little off the car. The
   achromatic curve's steep toe (L* 20-40) is kept off chromatic paints because a stretch
   there amplifies the exposure: the light 1.25x brighter moved a rendered red car's
   paint by ΔE2000 17 with it, 7.6 with these constants (9 with the former 1.6 above 0.1).
   Yellow (a chromatic paint whose swatch has a hue in ``YELLOW_HUES``, colour_name's
   yellow, 70-105 deg) is the one hue whose car paints are light (sRGB's most saturated yellow
   has luminance 0.93, red 0.21, blue 0.07), and its faces read as dim as a white car's (the
   cycles-dev yellow at L* 45-55, the paint 79): it is read on the achromatic scale. This
   adds no constant; on apollo-dev it raised the share 84 -> 88 %.
4. Chromaticity: the mean colour of the faces in the ``CHROMA_BAND`` (20th-80th percentile of
   luminance: the paint's middle tones, where a glint or a deep shadow does not wash the hue)
   scaled to that luminance. For a chromatic paint the band is taken among the faces whose
   saturation is above the ``HUE_SATURATION_QUANTILE`` (30th) only: the reflection adds a
   neutral light and a template's face that sits on a black roof, a tyre or the road is
   grey, so the least saturated faces are the least the paint's (blended by the weight of
   step 2). No white balance by the fitted light: the lighting fit's colour
   takes up part of the paint's own (with the first parameters, balancing by it lowered the share within
   ΔE2000 15 on apollo-dev from 64 to 60 % and on traffic from 63 to 54 %).

The scale this leaves is the camera's exposure. On the development sets that is not what limits
the estimate: dividing it by the true irradiance of the road (the manifests' asphalt albedo
and the road's level in the full image, measured only) leaves the spread of log(estimate /
true) as wide as before (white 0.64 -> 0.58 IQR, silver 0.61 -> 0.63, black 0.75 -> 0.58), and
the in-image references tried (the road in the crop, the tyres, the windows' level) widen it;
the road's level in the crop, the asphalt albedo, the sun's strength and the overcast flag each
correlate with the lightness error by |r| <= 0.24 on every set (the former parameters). Which side of the body the sun
lights and how well the template's faces sit on the car's own surfaces are what spread it. So
no reference enters the scale. Lightness is what limits the swatch: with the true L* and this
a*b*, 98 / 90 / 99 / 100 % of apollo / cycles / traffic / pose would lie within ΔE2000 15
(92 / 78 / 84 / 85 % with this L*; 88 / 70 / 81 / 72 % with the former stretch, Y' = Y + 3 (Y - 0.045)
above L* 25).

Two scales. The swatch (``paint_json``, the fit JSON's ``paint``) is the best single guess of
the paint a person would name, so its tone curve flattens where white and silver read alike.
Two photographs of one car read alike too, and the order of their readings is what tells a
white from a silver beside it: the colour cue (engine.evidence.colour.paint_of) compares
paints read ``for_comparison``, an achromatic lightness on the former stretch, which keeps that
order (Y' = Y + 3 (Y - 0.045) above L* 25, ``ACHROMATIC_GAIN``, ``ACHROMATIC_KNEE``); hue and
chroma are the same in both. Measured with the cue on the tone curve instead (the evidence
models refitted, `vmatch evaluate`, rank-1 k=1 / k=4, EER): apollo-dev galleries 74.1 -> 73.1 /
80.2 -> 80.8 %, located 72.0 -> 70.6 / 84.4 -> 79.0 %, traffic 30.2 -> 29.1 / 44.1 -> 42.4 %,
cycles-dev 75.1 -> 76.1 / 88.8 -> 89.2 %; verification EER apollo-dev 12.0 -> 10.0 %, cycles-dev
11.3 -> 15.0 %: no better overall, worse where a must-show was met.

Also tried and measured, and left out (apollo / cycles / traffic share within ΔE2000 15):
- The body read from the image's pixels instead of the faces, these steps on the pixels of
  the match crop: inside the fitted silhouette 90 / 70 / 81 % against the faces' 88 / 70 /
  81 %; GrabCut's vehicle (seeded by the silhouette, the crop's border background) 78 / 70 /
  81 %, the colour cue's AUC on apollo 0.943 -> 0.910. The silvers read too dark (the
  cycles-dev pickup at L* 38-42) read the same from the pixels: they are photographed so,
  the template's fit is not what darkens them. (With one stretch for every paint, GrabCut's
  pixels gave 72 / 68 / 81 % against 74 / 65 / 85 %.)
- The hue and the lightness of a chromatic paint both from its saturated faces (above the
  50th or 70th percentile): the AUC on cycles down to 0.81-0.88.
- Achromatic paints' a* b* shrunk towards grey (by the chromatic weight): apollo 88 -> 86 %,
  its AUC 0.943 -> 0.925.
- The stretch on every paint (the best apollo share then, 78 %, at (0.3, 60th, 4.0, 0.045))
  lowered the cue's AUC on cycles (0.870 -> 0.862) and broke the exposure check above; on
  achromatic paints only it holds both. A finer grid's best apollo share for the achromatic
  stretch (the 55th percentile, gain 5.0: one image more) lowered the cue's AUC on cycles to
  0.847, so the AUC on the other sets guarded the choice too.
- The tone curve on other percentiles, each fitted as ``ACHROMATIC_TONE`` was: the 50th, 70th,
  80th and 90th fit apollo-dev no better and read cycles-dev 57-68 %. A chromatic tone curve
  and a lightness ramp of its own fitted with it: apollo-dev 94 / 87 % but cycles-dev 75 -> 72
  and pose 88 -> 82 %: it did not transfer. A saturation ramp lowered for dark paints (for the
  cycles-dev dark-blue van, read as black): its saturated faces are not blue (one magenta),
  one image more.
- The body's upward faces (normal z above 0.9, 0.7 or 0.5: roof, bonnet, a pickup's bed) left
  out: cycles-dev 78 -> 80-82 %, but traffic 84 -> 83 and pose 85 -> 75-78 %.
- Not the fit: at the manifest's pose under the category's template (bench_paint_colour
  ``--true-pose``) the share is 90 / 72 / 83 % (pose 75 %) against the fitted 92 / 78 / 84 %
  (85 %); the swatch over the template views (median, pooled faces) no better (docs/RESULTS.md).

``SPECULAR_SHARE``, the quantiles, the band, the chromatic gain, its knee and the ramp were chosen on
apollo-dev/galleries (the share within ΔE2000 15, the white/silver swatches read dark and the
black ones read light, and the colour cue's same/different AUC, not below the former 0.914;
the hue's saturation quantile kept the apollo share, 84 %, and raised its AUC 0.925 -> 0.927)
and judged on cycles-dev/galleries, apollo-dev/traffic and apollo-dev/pose (bench.bench_paint_colour).

Worked number: grey body faces at sRGB 0.5 (lit, linear 0.214) and 0.2 (shadow), more lit
than shadowed, with black windows: no reflection to remove, saturation 0 (achromatic), the
lit side's 0.214 (L* 53.4) reads on the tone curve as L* 80 + 3.4 * 12 / 20 = 82.0, the swatch
is sRGB 0.80 (luminance 0.603, "white"); the same faces in red (saturation 1, chromatic)
read 0.214 + 1.5 * 0.014 = 0.235 in luminance.
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.mesh import PART_BODY, PART_WINDOW

SPECULAR_SHARE = 0.3  # share of the windows' linear colour taken as the body's clear-coat reflection
LIGHT_QUANTILE = 80.0  # luminance percentile of the corrected body faces that gives the lightness
CHROMA_BAND = (20.0, 80.0)  # luminance band of the body faces whose mean gives the chromaticity
INCIDENCE_GAIN = 2.5  # the chromatic paints' stretch of the lit side's lightness (step 3)
GAIN_KNEE = 0.2  # linear luminance (L* 52) below which a chromatic reading stays
ACHROMATIC_QUANTILE = 60.0  # the achromatic paints' luminance percentile (step 3)
ACHROMATIC_GAIN = 4.0  # the comparison scale's stretch of an achromatic reading (``for_comparison``)
ACHROMATIC_KNEE = 0.045  # linear luminance (L* 25) below which the comparison scale's reading stays
# The achromatic paints' tone curve (step 3): (reading, swatch) in L*, linearly interpolated.
ACHROMATIC_TONE = ((0.0, 0.0), (20.0, 5.0), (30.0, 40.0), (40.0, 72.0), (50.0, 80.0), (70.0, 92.0), (100.0, 92.0))
SATURATION_RAMP = (0.3, 0.6)  # middle tones' 1 - min/max: achromatic below, chromatic above
YELLOW_HUES = (70.0, 105.0)  # CIELAB hue angles (deg) of colour_name's yellow: read on the achromatic scale
HUE_SATURATION_QUANTILE = 30.0  # a chromatic paint's hue: the faces saturated above this percentile
MIN_FACES = 3  # body (window) faces needed for the body (reflection) estimate
_LUMA = np.array([0.2126, 0.7152, 0.0722])  # linear sRGB -> relative luminance Y
_M = np.array([[0.4124564, 0.3575761, 0.1804375], [0.2126729, 0.7151522, 0.0721750], [0.0193339, 0.1191920, 0.9503041]])
_WHITE = np.array([0.95047, 1.0, 1.08883])


def srgb_decode(c) -> np.ndarray:
    """sRGB-encoded 0-1 -> linear (IEC 61966-2-1): 0.5 -> 0.214."""
    c = np.clip(np.asarray(c, np.float64), 0, 1)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _lab_f(t) -> np.ndarray:
    """CIELAB's companding of a white-relative tristimulus value (cube root, linear toe)."""
    t = np.asarray(t, np.float64)
    return np.where(t > (6 / 29) ** 3, np.cbrt(t), t / (3 * (6 / 29) ** 2) + 4 / 29)


def srgb_to_lab(rgb) -> np.ndarray:
    """sRGB (0-1, ..., 3) -> CIELAB (D65)."""
    f = _lab_f(srgb_decode(rgb) @ _M.T / _WHITE)
    return np.stack([116 * f[..., 1] - 16, 500 * (f[..., 0] - f[..., 1]), 200 * (f[..., 1] - f[..., 2])], axis=-1)


GREY_CHROMA = 12.0  # CIELAB chroma under which a colour is named a grey (no hue)


def _lightness_chroma_hue(lab) -> tuple[float, float, float]:
    """L*, chroma C*ab and hue angle h (deg, 0-360) of a CIELAB colour: (50, 0, 10) -> 50, 10, 90."""
    L, a, b = (float(v) for v in lab)
    return L, math.hypot(a, b), math.degrees(math.atan2(b, a)) % 360


def colour_name(lab) -> str:
    """A plain name for a CIELAB colour: greys by lightness (chroma under 12), else by hue."""
    L, C, h = _lightness_chroma_hue(lab)
    if C < GREY_CHROMA:
        return "white" if L >= 80 else "silver" if L >= 58 else "grey" if L >= 18 else "black"
    if h < 40 or h >= 340:
        return "red" if L < 70 else "pink"
    if h < YELLOW_HUES[0]:
        return "brown" if L < 50 else "orange"
    if h < YELLOW_HUES[1]:
        return "yellow" if L >= 60 else "brown"
    if h < 190:
        return "green"
    if h < 300:
        return "blue"
    return "purple"


def srgb_encode(lin) -> np.ndarray:
    """Linear 0-1 -> sRGB-encoded: 0.214 -> 0.5."""
    c = np.clip(np.asarray(lin, np.float64), 0, 1)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def weighted_percentile(x: np.ndarray, w: np.ndarray, q: float) -> float:
    """The ``q``-th percentile (0-100) of ``x`` with weights ``w`` (midpoint interpolation):
    x = (1, 2, 3), w = (1, 1, 2), q = 50 -> 2.33."""
    order = np.argsort(x)
    xs, ws = np.asarray(x, np.float64)[order], np.asarray(w, np.float64)[order]
    cum = np.cumsum(ws) - 0.5 * ws
    return float(np.interp(q / 100 * ws.sum(), cum, xs))


def saturation(v) -> np.ndarray:
    """HSV saturation 1 - min/max of linear colours ``v`` (..., C) along the last axis:
    (0.4, 0.2, 0.1) -> 0.75."""
    v = np.asarray(v, np.float64)
    return 1.0 - v.min(axis=-1) / np.maximum(v.max(axis=-1), 1e-9)


def chromatic_weight(colour) -> float:
    """How chromatic a linear colour reads, 0 (achromatic) to 1 (chromatic): its saturation
    1 - min/max along ``SATURATION_RAMP``; one channel gives 1 (no saturation to tell).
    (0.2, 0.2, 0.21) -> saturation 0.05 -> 0; (0.39, 0.004, 0.004) -> 0.99 -> 1; 0.45 -> 0.5."""
    c = np.asarray(colour, np.float64)
    if c.size < 3:
        return 1.0
    sat = float(saturation(c))
    lo, hi = SATURATION_RAMP
    return float(np.clip((sat - lo) / (hi - lo), 0.0, 1.0))


def _stretched(lum: np.ndarray, w: np.ndarray, quantile: float, gain: float, knee: float) -> float:
    """The ``quantile`` of the faces' luminance, stretched by ``gain`` above ``knee`` (step 3)."""
    light = weighted_percentile(lum, w, quantile)
    return light + (gain - 1.0) * max(0.0, light - knee)


def lightness(y) -> np.ndarray:
    """CIE L* (0-100) of relative luminance ``y`` (0-1): 0.214 -> 53.4, 0.008 -> 7.2."""
    return 116 * _lab_f(np.clip(np.asarray(y, np.float64), 0.0, None)) - 16


def luminance(L) -> np.ndarray:
    """Relative luminance of CIE L* (the inverse of ``lightness``): 82.0 -> 0.603."""
    f = (np.asarray(L, np.float64) + 16) / 116
    return np.where(f > 6 / 29, f**3, 3 * (6 / 29) ** 2 * (f - 4 / 29))


def achromatic_level(lum: np.ndarray, w: np.ndarray) -> float:
    """An achromatic paint's luminance: the ``ACHROMATIC_QUANTILE`` of the faces' luminance
    through ``ACHROMATIC_TONE`` (step 3): a reading of L* 53.4 -> 82.0 (luminance 0.603)."""
    reading = float(lightness(weighted_percentile(lum, w, ACHROMATIC_QUANTILE)))
    knots, levels = zip(*ACHROMATIC_TONE)
    return float(luminance(np.interp(reading, knots, levels)))


def _middle_tones(v: np.ndarray, w: np.ndarray, lum: np.ndarray) -> np.ndarray:
    """The weighted mean colour of the faces in the ``CHROMA_BAND`` of luminance (all faces
    when fewer than ``MIN_FACES`` lie in it)."""
    lo, hi = (weighted_percentile(lum, w, q) for q in CHROMA_BAND)
    band = (lum >= lo) & (lum <= hi)
    if band.sum() < MIN_FACES:
        band = np.ones(len(lum), bool)
    return (v[band] * w[band, None]).sum(axis=0) / w[band].sum()


def _chromatic_hue(v: np.ndarray, w: np.ndarray, lum: np.ndarray, mid: np.ndarray) -> np.ndarray:
    """The middle tones of the faces saturated at least as the ``HUE_SATURATION_QUANTILE``
    (step 4), ``mid`` when fewer than ``MIN_FACES`` are."""
    sat = saturation(v)
    keep = sat >= weighted_percentile(sat, w, HUE_SATURATION_QUANTILE)
    return _middle_tones(v[keep], w[keep], lum[keep]) if keep.sum() >= MIN_FACES else mid


def paint_estimate(
    raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray, for_comparison: bool = False
) -> tuple[list[float], int, bool]:
    """(the swatch colour in sRGB 0-1, NaN when nothing was seen; the body faces it rests on;
    whether the windows gave the reflection estimate): the module docstring's steps.
    ``for_comparison``: an achromatic paint's lightness on the comparison scale (the reading
    stretched by ``ACHROMATIC_GAIN`` above ``ACHROMATIC_KNEE``, its order kept) instead of the
    swatch's tone curve; the colour cue compares on it (module docstring, "Two scales")."""
    vals = np.asarray(raw_texels, np.float64)
    cnt = np.asarray(raw_count, np.float64)
    C = vals.shape[1]
    parts = np.asarray(face_parts)
    ok = (cnt > 0) & np.isfinite(vals).all(axis=1)
    body = ok & (parts == PART_BODY)
    n_body = int(body.sum())
    sel = body if n_body >= MIN_FACES else ok
    if not sel.any():
        return [float("nan")] * C, 0, False
    v, w = srgb_decode(vals[sel]), cnt[sel]
    win = ok & (parts == PART_WINDOW)
    has_win = bool(win.sum() >= MIN_FACES) and n_body >= MIN_FACES
    if has_win:
        wv, ww = srgb_decode(vals[win]), cnt[win]
        spec = np.array([weighted_percentile(wv[:, c], ww, 50.0) for c in range(C)])
        v = np.clip(v - SPECULAR_SHARE * spec, 0.0, None)
    lum = v @ _LUMA if C == 3 else v[:, 0]
    mid = _middle_tones(v, w, lum)
    chromatic = chromatic_weight(mid)
    if C == 3 and 0.0 < chromatic and mid.sum() > 1e-9:  # chromaticities blended by the weight
        hue = _chromatic_hue(v, w, lum, mid)
        if hue.sum() > 1e-9:
            mid = mid.sum() * (chromatic * hue / hue.sum() + (1.0 - chromatic) * mid / mid.sum())
    mid_lum = float(mid @ _LUMA) if C == 3 else float(mid[0])
    if for_comparison:
        light_scale = _stretched(lum, w, ACHROMATIC_QUANTILE, ACHROMATIC_GAIN, ACHROMATIC_KNEE)
    else:
        light_scale = achromatic_level(lum, w)
    light = chromatic * _stretched(lum, w, LIGHT_QUANTILE, INCIDENCE_GAIN, GAIN_KNEE)
    light += (1.0 - chromatic) * light_scale
    colour = _at_level(mid, mid_lum, light)
    if C == 3 and chromatic > 0.0 and is_yellow(srgb_to_lab(colour)):  # a light hue: the light scale
        colour = _at_level(mid, mid_lum, light_scale)
    return [float(c) for c in colour], n_body, has_win


def _at_level(mid: np.ndarray, mid_lum: float, light: float) -> np.ndarray:
    """``mid``'s colour at luminance ``light``, sRGB-encoded 0-1 (brighter than white: the hue
    kept at white's level)."""
    colour = mid * (light / mid_lum) if mid_lum > 1e-9 else np.full(len(mid), light)
    if colour.max() > 1:
        colour = colour / colour.max()
    return np.clip(srgb_encode(colour), 0.0, 1.0)


def is_yellow(lab) -> bool:
    """Whether a CIELAB colour has a yellow hue (``YELLOW_HUES``, colour_name's yellow, chroma
    12 or more): (79, -3, 78) yes (hue 92 deg), (36, 58, 45) no (38 deg, red)."""
    _, C, h = _lightness_chroma_hue(lab)
    return C >= GREY_CHROMA and YELLOW_HUES[0] <= h < YELLOW_HUES[1]


def paint_colour(raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray) -> list[float]:
    """The swatch colour in sRGB 0-1 (see module docstring) from a fit's per-face raw colours."""
    return paint_estimate(raw_texels, raw_count, face_parts)[0]


def paint_json(raw_texels: np.ndarray, raw_count: np.ndarray, face_parts: np.ndarray) -> dict:
    """The contract's ``paint``: ``{"lab": [L*, a*, b*], "name"}`` (nulls when nothing was seen)."""
    rgb = paint_colour(raw_texels, raw_count, face_parts)
    if not all(math.isfinite(c) for c in rgb):
        return {"lab": [None, None, None], "name": None}
    lab = srgb_to_lab(rgb * 3 if len(rgb) == 1 else rgb)
    return {"lab": [round(float(v), 2) for v in lab], "name": colour_name(lab)}
