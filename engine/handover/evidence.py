"""Each handover decision's evidence, so a wrong one can be traced (issue 25).

The online matcher (engine.handover.online) keeps, for the last solve of a window, the pair
terms it summed: ``timing`` (nats), ``signature`` (nats, before ``robust``) and ``rerank``
(the stage-2 measurements' nats, summed); the cost of a pair is -(timing + robust(signature +
rerank)). ``decision_evidence`` reports them for the decided pair (for a "no match", for the
best pair it declined), with

* ``timing_r``: log(observed / predicted travel time) less the learned trend with the measured
  speed (engine.handover.fused); ``timing_z``: (r - mu) / sigma of the learned timing model,
  e.g. r = 0.039 with mu = 0, sigma = 0.04 is z = +0.975;
* ``signature_score``: the paper's score (norm of the per-direction correlations);
* ``rerank``: each stage-2 measurement's nats, e.g. {"grey_map": +1.2, "level": +0.9, ...};
* ``no_match_nats``: the cost of "no match" for the row (the pair is taken when its cost is
  lower); ``margin_nats``: the next-best option's cost minus the decided option's (how close
  the call was: below log 20 = 3.0 it is a close call; negative where the joint assignment
  gave the row's cheapest pair to another template), and ``runner_up``: that option's
  candidate id (None = "no match").

Numbers are rounded to 3 decimals; a missing measurement is left out.
"""

from __future__ import annotations

import math

import numpy as np

from .fused import EXTRA_FEATURES


def _r(x: float) -> float:
    return round(float(x), 3)


def decision_evidence(i: int, k: int, ids: list[str], terms: dict, R, Z_score, cost, c0, feas) -> dict:
    """Evidence of row ``i``'s decision (``k`` = chosen column, -1 = no match) in a window whose
    columns are the candidates ``ids``; ``terms`` = {"model", "timing", "signature",
    "rerank": {feature: (nT, nC)}} of the last solve."""
    row = np.where(feas[i], cost[i], np.inf)
    j = k if k >= 0 else (int(np.argmin(row)) if np.isfinite(row).any() else -1)
    own = float(cost[i, k]) if k >= 0 else float(c0[i])
    options = [(float(c0[i]), None)] + [(float(row[c]), ids[c]) for c in np.flatnonzero(np.isfinite(row))]
    rivals = [o for o in options if o[1] != (ids[k] if k >= 0 else None)]
    ev: dict = {"no_match_nats": _r(c0[i])}
    if rivals:
        best = min(rivals, key=lambda o: o[0])
        ev["margin_nats"] = _r(best[0] - own)
        ev["runner_up"] = best[1]
    if j < 0:
        return ev
    m = terms["model"]
    r = float(R[i, j])
    ev.update(
        {
            "pair": ids[j],
            "timing_r": _r(r),
            "timing_z": _r((r - m.timing.mu) / m.timing.sigma),
            "timing_nats": _r(terms["timing"][i, j]),
            "signature_score": _r(Z_score[i, j]),
            "signature_nats": _r(terms["signature"][i, j]),
        }
    )
    rr = {
        f: _r(v[i, j])
        for f, v in terms["rerank"].items()
        if f in EXTRA_FEATURES and math.isfinite(v[i, j]) and v[i, j] != 0.0
    }
    ev["rerank"] = rr
    ev["rerank_nats"] = _r(sum(rr.values()))
    return ev
