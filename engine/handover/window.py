"""The window's assignment: the Hungarian method with a private "no match" per template, the
rows' margins (close calls) and posteriors (confidence) - shared by the online matcher's stages.

Costs are negated log-likelihood ratios in nats (engine.handover.fused); ``FORBIDDEN`` marks a
pair outside the gate. Worked number: a row with options at costs [-3.0, -0.5] and "no match"
at 0.0 has margin 2.5 nats and posterior 1 / (1 + e^-2.5 + e^-3.0) = 0.88 for its best pair.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

FORBIDDEN = 1e9


def solve(cost: np.ndarray, c0: np.ndarray) -> np.ndarray:
    """Hungarian over [cost | diag(c0)]: the chosen column per row, -1 = no match."""
    nT, nC = cost.shape
    if nT == 0:
        return np.zeros(0, int)
    full = np.full((nT, nC + nT), FORBIDDEN)
    full[:, :nC] = cost
    full[np.arange(nT), nC + np.arange(nT)] = c0
    rows, cols = linear_sum_assignment(full)
    pick = np.full(nT, -1)
    for r, c in zip(rows, cols):
        if c < nC and cost[r, c] < FORBIDDEN:
            pick[r] = c
    return pick


def margins(cost: np.ndarray, c0: np.ndarray, pick: np.ndarray) -> np.ndarray:
    """Per row: cost of the second-best option minus the best (options: pairs and no match)."""
    opts = np.concatenate([cost, c0[:, None]], axis=1)
    if opts.shape[1] < 2:
        return np.full(len(c0), np.inf)
    part = np.sort(opts, axis=1)[:, :2]
    return part[:, 1] - part[:, 0]


def confidence(cost, c0, pick, feas) -> tuple[np.ndarray, np.ndarray]:
    """Posterior of each row's chosen option: the softmax of -cost over the row's options (its
    pairs and no match), and for a pair also over the column's rival templates; the smaller.
    Also each row's posterior of "no match"."""
    nT, nC = cost.shape
    out, none = np.zeros(nT), np.zeros(nT)
    for i in range(nT):
        opts = np.concatenate([cost[i][feas[i]], [c0[i]]])
        own = cost[i, pick[i]] if pick[i] >= 0 else c0[i]
        p_row = 1.0 / np.exp(own - opts).sum()
        none[i] = 1.0 / np.exp(c0[i] - opts).sum()
        if pick[i] >= 0:
            col = cost[:, pick[i]][feas[:, pick[i]]]
            p_col = 1.0 / np.exp(own - col).sum()
            p_row = min(p_row, p_col)
        out[i] = p_row
    return out, none
