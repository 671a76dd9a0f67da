"""Fitting an evidence model (engine.evidence.fusion) on labelled pairs of one development set.

Two steps, each a maximum-likelihood logistic fit with same and different pairs weighted to
count equally (the model's prior is 0.5 whatever the mix of pairs):

1. per cue, on the pairs where it is known: ``log_odds = r ** gamma * (a + b t(x))`` with
   ``b <= 0`` (monotone), ``gamma`` in ``GAMMA_RANGE`` and a unit Gaussian prior on the
   standardised slope (``SLOPE_RIDGE``, as engine.decision.calibration), so perfectly
   separated development pairs still give a finite LLR; a class-level cue's "same" side is
   bounded by ``CLASS_SHARE`` (a prior, not fitted). The paint (``CONDITION_ON``) is fitted
   first, on every pair; every other cue on the pairs whose paints agree (the paint's LLR
   above 0), because that is the question it has to answer in the sum: given one paint, is
   it one car? Fitted on every pair, the NMD learns how well it tells a red toy from a blue
   one, which the paint already said, and says "same" for two white cars (the chain rule:
   ``P(nmd, colour | same) = P(colour | same) P(nmd | colour, same)``; conditioning on
   agreement is its approximation where it matters). Too few agreeing pairs (``MIN_PAIRS`` of
   each kind): that cue is fitted on every pair;
2. the cue weights: ``log_odds = sum_c w_c shrunk_c`` over every pair (a missing cue's
   ``shrunk_c`` is 0), ``w_c`` in ``WEIGHT_RANGE`` with a Gaussian prior of width
   ``1 / sqrt(WEIGHT_RIDGE)`` around 1 (naive Bayes): where two cues carry the same
   information the data lower their weights.

Worked number: 80 same and 700 different pairs weigh 780 / (2 * 80) = 4.875 and
780 / (2 * 700) = 0.557 each; a cue that is never known on the pairs gets no model. On
cycles-dev (8 vehicles x 5 images, manifest boxes) 68 of the 80 same and 99 of the 700
different pairs agree on the paint: the NMD, shape and detail are fitted on those 167.
Measured when chosen (the packaged model fitted on cycles-dev, judged on apollo-dev;
``vmatch evaluate verification``'s pairs): apollo-dev/traffic different cars of one paint
called "same" 803 -> 431 of 1,400, decision error 11.5 -> 4.5 %, ECE 0.162 -> 0.100, unsure
35 -> 51 %; apollo-dev galleries 16 -> 9 of 50, ECE 0.047 -> 0.056; rank-1 at k = 1 within a
point either way (galleries 75.0 -> 74.2 %, traffic 29.3 -> 29.5 %; docs/RESULTS.md).
"""

from __future__ import annotations

import math

import numpy as np

from engine.core.errors import InputError

from .cues import CueMatrices
from .fusion import DEFAULT_CLIP, CueModel, EvidenceModel, now_iso

GAMMA_RANGE = (0.0, 3.0)
WEIGHT_RANGE = (0.0, 2.0)
SLOPE_RIDGE = 1.0
WEIGHT_RIDGE = 2.0
MIN_PAIRS = 4  # of each kind, for a cue to be modelled
# The transform per cue: NMD and detail ln x (ratio-like), the colour and shape distances ln(1 + x).
TRANSFORM_OF = {"nmd": ("log", 1e-4), "colour": ("log1p", 1e-4), "shape": ("log1p", 1e-4), "detail": ("log", 1e-4)}
# Class-level cues: many vehicles share a paint or a body shape, so their agreement can say at
# most ln(1 / the share of the commonest class) for "same" (``max_same``), whatever a
# development set of few, distinct vehicles suggests: white is about 30 % of cars on the road
# (ln(1 / 0.3) = 1.2), the commonest body type about 40 % (0.9). Disagreement keeps the full bound.
CLASS_SHARE = {"colour": 0.3, "shape": 0.4}
# The cue fitted on every pair first; the others on the pairs where it agrees (module docstring).
CONDITION_ON = "colour"


def _balanced_weights(y: np.ndarray) -> np.ndarray:
    n, ns = len(y), int(y.sum())
    return np.where(y, n / (2.0 * max(ns, 1)), n / (2.0 * max(n - ns, 1)))


def _nll(z, y, w):
    """Weighted logistic negative log-likelihood of log-odds ``z`` and its gradient in z."""
    p = 0.5 * (1.0 + np.tanh(0.5 * z))
    ll = np.where(y, np.logaddexp(0, -z), np.logaddexp(0, z))
    return float(np.sum(w * ll)), w * (p - y)


def fit_cue(x, r, same, name: str, clip: float = DEFAULT_CLIP) -> CueModel | None:
    """Step 1 of the module docstring for one cue: distances ``x``, reliabilities ``r``,
    labels ``same``; None when too few same or different pairs know the cue."""
    from scipy.optimize import minimize

    transform, floor = TRANSFORM_OF.get(name, ("log", 1e-4))
    proto = CueModel(0.0, 0.0, transform=transform, floor=floor, clip=clip)
    x, r, y = (np.asarray(v, np.float64).ravel() for v in (x, r, same))
    y = y.astype(bool)
    ok = np.isfinite(x) & (np.nan_to_num(r) > 0)
    if y[ok].sum() < MIN_PAIRS or (~y[ok]).sum() < MIN_PAIRS:
        return None
    t, r, y = proto.t(x[ok]), np.clip(r[ok], 0, 1), y[ok]
    w = _balanced_weights(y)
    mu, sd = float(t.mean()), float(t.std()) or 1.0
    z = (t - mu) / sd

    def f(theta):
        alpha, beta, gamma = theta
        rg = r**gamma
        v, g = _nll(rg * (alpha + beta * z), y, w)
        lr = np.log(np.maximum(r, 1e-12))
        grad = [float(np.sum(g * rg)), float(np.sum(g * rg * z)) + SLOPE_RIDGE * beta]
        grad.append(float(np.sum(g * rg * lr * (alpha + beta * z))))
        return v + 0.5 * SLOPE_RIDGE * beta**2, np.array(grad)

    res = minimize(
        f, np.array([0.0, -1.0, 1.0]), jac=True, method="L-BFGS-B", bounds=[(-50, 50), (-50, 0), GAMMA_RANGE]
    )
    alpha, beta, gamma = (float(v) for v in res.x)
    b = beta / sd
    pairs = {"same": int(y.sum()), "different": int((~y).sum())}
    share = CLASS_SHARE.get(name)
    top = None if share is None else round(-math.log(share), 4)
    return CueModel(alpha - b * mu, b, gamma, 1.0, transform, floor, clip, top, {"pairs": pairs})


def fit_weights(shrunk: dict[str, np.ndarray], same) -> dict[str, float]:
    """Step 2: the cue weights (module docstring) from each cue's shrunk LLR per pair."""
    from scipy.optimize import minimize

    names = list(shrunk)
    F = np.stack([np.asarray(shrunk[n], np.float64).ravel() for n in names], axis=1)
    y = np.asarray(same, bool).ravel()
    w = _balanced_weights(y)

    def f(theta):
        v, g = _nll(F @ theta, y, w)
        return v + 0.5 * WEIGHT_RIDGE * float(np.sum((theta - 1) ** 2)), F.T @ g + WEIGHT_RIDGE * (theta - 1)

    res = minimize(f, np.ones(len(names)), jac=True, method="L-BFGS-B", bounds=[WEIGHT_RANGE] * len(names))
    return {n: float(v) for n, v in zip(names, res.x)}


def fit_evidence_model(
    cues: CueMatrices,
    same,
    spectrum: str,
    source: dict | None = None,
    thresholds: tuple[float, float] = (0.1, 0.9),
    clip: float = DEFAULT_CLIP,
) -> EvidenceModel:
    """An EvidenceModel from labelled pairs: ``cues`` with one value per pair (any shape,
    flattened alike with ``same``); ``source`` names the data (kept in the record, with the
    pair counts). InputError when no cue can be modelled."""
    y = np.asarray(same, bool).ravel()
    models = {}
    agree = np.ones(len(y), bool)
    first = cues.values.get(CONDITION_ON)
    if first is not None:
        m = fit_cue(first, cues.reliability[CONDITION_ON], y, CONDITION_ON, clip)
        if m is not None:
            models[CONDITION_ON] = m
            agree = np.ravel(m.llr(np.ravel(first))) > 0
    for name, x in cues.values.items():
        if name == CONDITION_ON:
            continue
        x, r = np.ravel(x), np.ravel(cues.reliability[name])
        m = fit_cue(x[agree], r[agree], y[agree], name, clip) if not agree.all() else None
        if m is not None:
            m = CueModel(**{**m.__dict__, "extra": {**m.extra, "given": f"{CONDITION_ON} agrees"}})
        else:  # too few pairs agree on the paint (or no paint): every pair
            m = fit_cue(x, r, y, name, clip)
        if m is not None:
            models[name] = m
    if not models:
        raise InputError("an evidence model needs a few comparable same-vehicle and different-vehicle pairs")
    shrunk = {n: m.shrunk(np.ravel(cues.values[n]), np.ravel(cues.reliability[n])) for n, m in models.items()}
    for n, wt in fit_weights(shrunk, y).items():
        models[n] = CueModel(**{**models[n].__dict__, "weight": wt})
    src = {**(source or {}), "pairs": {"same": int(y.sum()), "different": int((~y).sum())}}
    return EvidenceModel(spectrum, models, 0.5, thresholds[1], thresholds[0], now_iso(), src)
