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

The stage-2 measurement ``grey_map`` of a pair is log of the RMS of ``qa - qb - offset``
(log units; ``MIN_RMS`` keeps identical distributions finite). Unlike ``grey_shape`` (which
removes the pair's own mean difference and so forgets the paint's level) it keeps the level
and removes only what the cameras do. Worked number: qa - qb = [0.30, 0.25, 0.20, ...] and a
learned offset [0.28, 0.25, 0.22, ...] leave residuals of about +-0.02: RMS 0.02, grey_map =
log(0.02) = -3.9, where a pair of white against grey paint (residual ~0.4) gives -0.9.
"""

from __future__ import annotations

import math

import numpy as np

N_QUANTILES = 10
PRIOR_TEMPLATES = 5.0  # pseudo-templates behind the zero offset a fresh pair starts from
MIN_RMS = 1e-4


class GreyMap:
    """The learned per-quantile offset ``qa - qb`` of one camera pair (see module docstring)."""

    def __init__(self, state: dict | None = None) -> None:
        self.n = 0.0
        self.s1 = np.zeros(N_QUANTILES)
        if state:
            self.n = float(state["n"])
            self.s1 = np.asarray(state["s1"], float).reshape(N_QUANTILES)

    @property
    def offset(self) -> np.ndarray:
        """The offset (N_QUANTILES,): the mean difference shrunk towards 0 by the prior; 20
        templates of mean difference 0.25 give 20 * 0.25 / (5 + 20) = 0.20."""
        return self.s1 / (PRIOR_TEMPLATES + self.n)

    def add_template(self, qa, qbs) -> None:
        """One finalized template's quantiles ``qa`` and its gated candidates' ``qbs`` (k, 10);
        nothing when either is missing."""
        if qa is None or qbs is None or len(qbs) == 0:
            return
        qa = np.asarray(qa, float)
        qb = np.asarray(qbs, float).reshape(-1, N_QUANTILES).mean(0)
        if qa.shape != (N_QUANTILES,) or not (np.isfinite(qa).all() and np.isfinite(qb).all()):
            return
        self.n += 1.0
        self.s1 = self.s1 + (qa - qb)

    def distance(self, qa, qb, offset: np.ndarray | None = None) -> float:
        """log RMS of ``qa - qb - offset`` (NaN when either vector is missing or malformed)."""
        if qa is None or qb is None or len(qa) != N_QUANTILES or len(qb) != N_QUANTILES:
            return math.nan
        off = self.offset if offset is None else offset
        d = np.asarray(qa, float) - np.asarray(qb, float) - off
        return math.log(max(float(np.sqrt((d * d).mean())), MIN_RMS))

    def to_dict(self) -> dict:
        return {"n": self.n, "s1": self.s1.tolist()}
