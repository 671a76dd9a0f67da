"""Per-camera-pair photometric normalisation of grey-level distributions, learned online.

Two tunnel cameras see one vehicle through different lamps, grey-conversion weights, gamma
and exposure, so the same paint gives different grey levels: the downstream crop's log grey
quantiles ``qa`` (engine.handover.batch.grey_quantiles: log(q + 0.01) at 5 %, 15 %, ..., 95 %)
differ from the upstream crop's ``qb`` by a camera-pair response ``offset`` (one value per
quantile, not one number: a gamma of 1.12 shifts dark quantiles more than bright ones) plus
what tells vehicles apart. Both cameras see the same traffic, so the mean of ``qa - qb`` over
*every* gated pair (same or not) estimates the offset without any match: each finalized
template adds its quantiles minus the mean of its gated candidates' (weight 1 per template),
on top of a zero prior worth ``PRIOR_TEMPLATES`` templates.

``distance`` is log of the RMS of ``qa - qb - offset`` (log units; ``MIN_RMS`` keeps identical
distributions finite). Unlike ``grey_shape`` (which removes the pair's own mean difference and
so forgets the paint's level) it keeps the level and removes only what the cameras do. Worked
number: qa - qb = [0.30, 0.25, 0.20, ...] and a learned offset [0.28, 0.25, 0.22, ...] leave
residuals of about +-0.02: RMS 0.02, log(0.02) = -3.9, where a pair of white against grey
paint (residual ~0.4) gives -0.9.

The RMS weighs every quantile alike, but the cameras' response is not one curve: a paint's hue
moves its grey level differently through each camera's lamp and grey weights, the dark
quantiles (windows, tyres, shadow) scatter three times as much as the bright ones, and
neighbouring quantiles move together. So the stage-2 measurement ``grey_map`` of a pair
(``divergence``) is the 10-D difference ``d = qa - qb`` weighed by two Gaussians, full
covariance, learned online: ``same`` from the confident matches (``add_match``, weighted by
their confidence, on a prior worth 2 vehicles of spread 0.3 per quantile) and ``different``
from every gated pair of the finalized templates (``add_template``); ``grey_map = log
p_different(d) - log p_same(d)``, nats against the pair (smaller = more alike), which the
re-rank then calibrates as a 1-D measurement like the others. On apollo-dev's truth it tells
same pairs from gated others with AUC 0.89 against the RMS's 0.81 (cycles-dev 0.94 / 0.84).
"""

from __future__ import annotations

import math

import numpy as np

from .densities import GaussianN

N_QUANTILES = 10
SAME_PRIOR = (0.3, 2.0)  # spread per quantile and weight (vehicles) of the same-pair prior
DIFF_PRIOR = (0.6, 1.0)
PRIOR_TEMPLATES = 5.0  # pseudo-templates behind the zero offset a fresh pair starts from
MIN_RMS = 1e-4


class GreyMap:
    """The learned per-quantile offset ``qa - qb`` of one camera pair (see module docstring)."""

    def __init__(self, state: dict | None = None) -> None:
        self.n = 0.0
        self.s1 = np.zeros(N_QUANTILES)
        self.same = GaussianN(np.zeros(N_QUANTILES), SAME_PRIOR[0], n0=SAME_PRIOR[1])
        self.diff = GaussianN(np.zeros(N_QUANTILES), DIFF_PRIOR[0], n0=DIFF_PRIOR[1])
        if state:
            self.n = float(state["n"])
            self.s1 = np.asarray(state["s1"], float).reshape(N_QUANTILES)
            if "same" in state:  # a state stored before the Gaussians existed starts them afresh
                self.same, self.diff = GaussianN(**state["same"]), GaussianN(**state["diff"])
        self._factors: list | None = None  # (mean, inverse Cholesky factor, log det / 2) of same, diff

    @property
    def offset(self) -> np.ndarray:
        """The offset (N_QUANTILES,): the mean difference shrunk towards 0 by the prior; 20
        templates of mean difference 0.25 give 20 * 0.25 / (5 + 20) = 0.20."""
        return self.s1 / (PRIOR_TEMPLATES + self.n)

    def add_template(self, qa, qbs) -> None:
        """One finalized template's quantiles ``qa`` and its gated candidates' ``qbs`` (k, 10):
        the offset and the "different" Gaussian learn from them; nothing when either is missing."""
        if qa is None or qbs is None or len(qbs) == 0:
            return
        qa = np.asarray(qa, float)
        qb = np.asarray(qbs, float).reshape(-1, N_QUANTILES).mean(0)
        if qa.shape != (N_QUANTILES,) or not (np.isfinite(qa).all() and np.isfinite(qb).all()):
            return
        self.n += 1.0
        self.s1 = self.s1 + (qa - qb)
        self.diff.add(qa[None, :] - np.asarray(qbs, float).reshape(-1, N_QUANTILES))
        self._factors = None

    def add_match(self, qa, qb, w: float) -> None:
        """A confident match's quantiles: their difference feeds the "same" Gaussian (weight
        ``w``, its confidence); nothing when either is missing or malformed."""
        if not _valid(qa) or not _valid(qb):
            return
        self.same.add((np.asarray(qa, float) - np.asarray(qb, float))[None, :], np.array([float(w)]))
        self._factors = None

    def divergence(self, qa, qb) -> float:
        """``grey_map``: log p_different(qa - qb) - log p_same(qa - qb), nats (NaN when either
        vector is missing or malformed)."""
        if not _valid(qa) or not _valid(qb):
            return math.nan
        if self._factors is None:  # factored once per change, not per pair
            self._factors = []
            for g in (self.same, self.diff):
                m, cov = g.params()
                L = np.linalg.cholesky(cov)
                self._factors.append((m, np.linalg.inv(L), float(np.log(np.diag(L)).sum())))
        d = np.asarray(qa, float) - np.asarray(qb, float)
        (ms, Ls, hs), (md, Ld, hd) = self._factors
        zs, zd = Ls @ (d - ms), Ld @ (d - md)
        return float(0.5 * (zs @ zs - zd @ zd) + hs - hd)

    def distance(self, qa, qb, offset: np.ndarray | None = None) -> float:
        """log RMS of ``qa - qb - offset`` (NaN when either vector is missing or malformed)."""
        if qa is None or qb is None or len(qa) != N_QUANTILES or len(qb) != N_QUANTILES:
            return math.nan
        off = self.offset if offset is None else offset
        d = np.asarray(qa, float) - np.asarray(qb, float) - off
        return math.log(max(float(np.sqrt((d * d).mean())), MIN_RMS))

    def to_dict(self) -> dict:
        return {"n": self.n, "s1": self.s1.tolist(), "same": self.same.to_dict(), "diff": self.diff.to_dict()}


def _valid(q) -> bool:
    return q is not None and len(q) == N_QUANTILES and bool(np.isfinite(np.asarray(q, float)).all())
