"""The online matcher's window solve (engine.handover.online, step phases 1-2): stage 1
(timing + signatures) with hard EM over the window's tentative matches, then the stage-2
re-rank that finds the close calls.

The EM solves the window, refits the pair's model on its tentative matches
(``PairModel.with_window``) and solves again, ``EM_ITERS`` solves in all; the first tentative
matches take no "no match" unless the template's partner may predate the upstream camera
(coverage < 0.5). Worked number: a row whose stage-1 best and second-best options cost -4.0
and -1.5 nats has margin 2.5 < log 20 = 3.0, a close call (``CLOSE_CALL_NATS``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .fused import EXTRA_FEATURES, Limits, PairModel, robust
from .window import FORBIDDEN
from .window import margins as _margins
from .window import solve as _solve

CLOSE_CALL_NATS = math.log(20.0)  # best and second-best options within a factor 20 of odds
EM_ITERS = 4  # solve, refit on the window's tentative matches, solve again ...


@dataclass
class Window:
    """One step's matrices: templates ``T`` and open candidates ``C`` in (t, id) order; per pair
    the Fisher z ``Z`` (nT, nC, D), the paper's score ``S``, the timing residual ``R`` (NaN =
    outside the gate), the stage-2 measurements ``X``; ``feas`` = gated, ``n_gated`` per row."""

    T: list
    C: list
    Z: np.ndarray
    S: np.ndarray
    R: np.ndarray
    X: dict[str, np.ndarray]
    feas: np.ndarray
    n_gated: np.ndarray


@dataclass
class Solution:
    """The window's last solve: stage-1 and final costs and picks, "no match" costs ``c0``, the
    close calls, the coverage it used and the pair terms it summed (engine.handover.evidence)."""

    cost1: np.ndarray
    cost: np.ndarray
    c0: np.ndarray
    pick1: np.ndarray
    pick: np.ndarray
    close: np.ndarray
    cover: np.ndarray
    terms: dict


def solve_window(m: PairModel, w: Window, cover: np.ndarray, limits: Limits, rerank: bool) -> Solution:
    """Stage 1 (timing + signatures) over the window, then stage 2 for the close calls."""
    Z, R, X, feas = w.Z, w.R, w.X, w.feas
    nT, nC = R.shape
    width = math.log(limits.v_max_kmh / limits.v_min_kmh)
    llr1 = np.full((nT, nC), -np.inf)
    tim = np.zeros((nT, nC))
    sig = np.zeros((nT, nC))
    if feas.any():
        tim[feas] = m.timing_llr(R[feas], width)
        sig[feas] = m.signature_llr(Z[feas])
        llr1[feas] = tim[feas] + robust(sig[feas])
    c0 = m.no_match_cost(w.n_gated, cover)
    cost1 = np.where(feas, -llr1, FORBIDDEN)
    pick1 = _solve(cost1, c0)
    close = (_margins(cost1, c0, pick1) < CLOSE_CALL_NATS) & rerank
    cost, pick = cost1, pick1
    if rerank and feas.any():
        # every row takes the stage-2 evidence (it is measured for every pair anyway): a
        # pick decisive on timing and signatures alone can still be contradicted by it, and
        # its rival then needs the re-ranked cost too; a row it moved counts as a close call
        per = {f: np.where(feas, m.extra_llr(f, np.where(feas, X[f], np.nan)), 0.0) for f in EXTRA_FEATURES}
        extra = sum(per.values())
        cost = np.where(feas, -(tim + robust(sig + extra)), FORBIDDEN)
        pick = _solve(cost, c0)
        close = close | (pick != pick1)
    terms = {"model": m, "timing": tim, "signature": sig, "rerank": per if rerank and feas.any() else {}}
    return Solution(cost1, cost, c0, pick1, pick, close, cover, terms)


def em_solve(
    model: PairModel, w: Window, coverage: Callable[[PairModel], np.ndarray], limits: Limits, rerank: bool
) -> Solution:
    """Hard EM: solve the window, refit ``model`` on its tentative matches, ``EM_ITERS`` solves;
    ``coverage(m)`` gives each template's coverage under the model ``m``."""
    Z, R, X, feas = w.Z, w.R, w.X, w.feas
    m = model
    for it in range(EM_ITERS):
        cover = coverage(m)
        sol = solve_window(m, w, cover, limits, rerank)
        if it == EM_ITERS - 1 or not feas.any():
            break
        pick = sol.pick
        if it == 0:
            # the first tentative matches take no "no match" (under a wide prior every pair
            # looks weak, and a window that matched nothing would learn nothing), except a
            # template whose partner may predate the upstream camera (coverage < 0.5)
            pick = _solve(sol.cost, np.where(cover > 0.5, FORBIDDEN / 2, sol.c0))
        rows = np.flatnonzero(pick >= 0)
        cols = pick[rows]
        others = feas.copy()
        others[rows, cols] = False
        m = model.with_window(
            R[rows, cols],
            Z[rows, cols],
            {f: X[f][rows, cols] for f in EXTRA_FEATURES},
            Z[others],
            {f: X[f][others] for f in EXTRA_FEATURES},
        )
    return sol
