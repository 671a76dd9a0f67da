"""Two-tone bodies and half-shadowed bodies: the samples of the dominant paint tone
(``dominant_tone``: chromaticity clusters) and of the sunlit mode (``bright_cluster``), which
``engine.photometry.reflectance`` refits alone.
"""

from __future__ import annotations

import math

import numpy as np

from .light_model import MIN_BODY_PIXELS


def dominant_tone(
    I: np.ndarray,
    min_frac: float = 0.1,
    min_sep: float = 0.1,
    max_dark_ratio: float = 0.25,
    clear_sep: float = 0.45,
    max_samples: int = 1500,
) -> np.ndarray:
    """(M,) bool: the samples of the body's dominant paint when it shows two hues, else all.

    Chromaticity ``I_c / sum I`` does not depend on the shading (one light colour for all
    channels), so a two-tone body (yellow with a black roof, red with a white roof) splits
    into two clusters whatever the light. 2-medians on it (spread: median distance to the
    centre); the split is taken when both clusters hold ``min_frac`` of the samples, their
    centres lie ``min_sep`` and three spreads of the tighter cluster apart, AND either the
    darker cluster's median brightness is at most ``max_dark_ratio`` of the brighter one's
    (a black roof or trim: the light-from-below fit the split exists for) or the centres
    lie ``clear_sep`` apart (a saturated paint beside a neutral one: red body, white roof,
    0.56 apart). Glossy paint mirrors sky and ground about as bright as the paint and, mixed
    with it, less than ``clear_sep`` from it (cycles-dev: 0.2-0.37); splitting on those
    reflections picked different clusters in different views of one car and broke the
    per-texel maps (nearest-neighbour rate of "full" 1.0 -> 0.92). The dominant tone is the
    brighter one when the other is dark, whatever its area (a black roof over 57 % of a
    yellow body still loses), else the larger one (a red body with a white roof stays red).
    One channel (NIR): all samples. Worked number:
    yellow (0.72, 0.55, 0.05) has chromaticity (0.55, 0.42, 0.04), black (1/3, 1/3, 1/3):
    0.4 apart (< 0.45), their brightness ratio 0.05 * 3 / 1.32 = 0.11 (< 0.25): split.
    """
    M, C = I.shape
    keep = np.ones(M, bool)
    if C < 2 or M < 2 * MIN_BODY_PIXELS:
        return keep
    tot = I.sum(1)
    chroma = I / np.maximum(tot, 1e-3)[:, None]
    step = max(1, M // max_samples)
    X = chroma[::step]
    # Deterministic start: the sample farthest from the mean, then the one farthest from it.
    c0 = X[np.argmax(((X - X.mean(0)) ** 2).sum(1))]
    c1 = X[np.argmax(((X - c0) ** 2).sum(1))]
    cent = np.stack([c0, c1])
    for _ in range(10):
        lab = ((X[:, None] - cent[None]) ** 2).sum(-1).argmin(1)
        if lab.min() == lab.max():
            return keep
        # Medians: noisy dark pixels leaking into the bright cluster do not drag its centre.
        cent = np.stack([np.median(X[lab == k], axis=0) for k in (0, 1)])
    frac = np.array([(lab == k).mean() for k in (0, 1)])
    # The tighter cluster's spread: a dark tone's chromaticity is noisy, a bright one's is not;
    # one noisy blob (a black car) split in two stays under 3 spreads apart.
    spread = min(np.median(np.sqrt(((X[lab == k] - cent[k]) ** 2).sum(1))) for k in (0, 1))
    sep = float(np.linalg.norm(cent[0] - cent[1]))
    if frac.min() < min_frac or sep < max(min_sep, 3.0 * spread):
        return keep
    bright = np.array([np.median(tot[::step][lab == j]) for j in (0, 1)])
    dark = bright.min() <= max_dark_ratio * bright.max()
    if not dark and sep < clear_sep:
        return keep
    dist = np.sqrt(((chroma[:, None] - cent[None]) ** 2).sum(-1))  # (M, 2)
    lab_all = dist.argmin(1)
    # A dark tone only ever loses (its light-from-below fit is the failure); between two
    # lit paints the larger share is the body colour.
    k = int(np.argmax(bright)) if dark else int(np.argmax(frac))
    # Only samples near the dominant centre: noisy dark pixels of the other tone that 2-medians
    # put on this side would otherwise drag the light towards explaining them.
    rad = min(0.5 * sep, 4.0 * float(np.median(dist[lab_all == k, k])))
    dom = (lab_all == k) & (dist[:, k] <= rad)
    # And bright enough for its chromaticity to say which tone it is: the noise of a pixel's
    # chromaticity grows as 1 / brightness (the tone's own spread at its median brightness),
    # and a few black-roof pixels let in by noise, lit where the body is not, can flip the
    # light's slope. Never darker than 15 % of the tone's lit level (an attached shadow keeps
    # ~25 % of it under a 0.2 ambient).
    spread_dom = float(np.median(dist[dom, k]))
    lo = 0.15 * np.quantile(tot[dom], 0.9)
    sure = max(lo, 6.0 * spread_dom * float(np.median(tot[dom])) / sep)
    return dom & (tot >= (sure if (dom & (tot >= sure)).sum() >= 0.3 * dom.sum() else lo))


def bright_cluster(
    I: np.ndarray, pred: np.ndarray, min_frac: float = 0.15, min_ratio: float = 1.5
) -> np.ndarray | None:
    """The samples of the brighter mode when the image-to-model ratio is bimodal, else None.

    A cast shadow over ~half the body (or a second tone of one hue) leaves a blended fit
    whose ratio ``sum I / sum pred`` splits into a bright and a dark mode; the bright one is
    the sunlit paint (a shadow only darkens). 2-means on the log ratio of the well-lit
    samples; a split counts when both modes hold ``min_frac`` of them and their medians are
    ``min_ratio`` and 4 robust spreads apart (noise alone: ~2.7). Samples the model barely
    lights (attached shadow, ratio mostly noise) stay with the bright mode.
    """
    ps = pred.sum(1)
    lit = ps > 0.3 * np.quantile(ps, 0.9)
    if lit.sum() < 4 * MIN_BODY_PIXELS:
        return None
    lq = np.log(np.maximum(I.sum(1), 1e-4) / np.maximum(ps, 1e-4))
    x = lq[lit]
    thr = float(np.median(x))
    for _ in range(20):
        lo, hi = x[x <= thr], x[x > thr]
        if len(lo) == 0 or len(hi) == 0:
            return None
        new = 0.5 * (lo.mean() + hi.mean())
        if abs(new - thr) < 1e-6:
            break
        thr = new
    lo, hi = x[x <= thr], x[x > thr]
    if min(len(lo), len(hi)) < min_frac * len(x):
        return None
    sep = np.median(hi) - np.median(lo)
    spread = 1.4826 * max(np.median(np.abs(lo - np.median(lo))), np.median(np.abs(hi - np.median(hi))))
    if sep < math.log(min_ratio) or sep < 4.0 * spread:
        return None
    return (lq > thr) | ~lit
