"""Recognition rates of a distance matrix in closed form (Hou et al.'s protocol, see
``engine.evaluation.recognition_eval``): expected rank-1 over every choice of k gallery images
per vehicle, CMC at k = 1, and the share of comparable pairs. NaN distances count as +inf.

Worked number: own-vehicle NMDs [1, 3] against one rival's [2, 4] give a rank-1 rate of 3/4
at k = 1 (pairs (1,2) (1,4) (3,4) win, (3,2) loses) and 1 at k = 2 (minima 1 < 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

CMC_RANKS = 5
# --------------------------------------------------------------------------- protocol (exact)


def nan_as_inf(values) -> np.ndarray:
    """Float copy with NaN (no comparison) turned into +inf (never wins); +inf stays +inf."""
    a = np.array(values, dtype=np.float64)
    a[np.isnan(a)] = np.inf
    return a


def _min_above_fraction(values: np.ndarray, x: float, k: int) -> float:
    """P(min of a uniformly random k-subset of ``values`` > x) = C(#values > x, k) / C(n, k)."""
    return math.comb(int(np.count_nonzero(values > x)), k) / math.comb(len(values), k)


def expected_rank1(own: np.ndarray, rivals: Sequence[np.ndarray], k: int) -> float:
    """Rank-1 rate of one probe averaged over every gallery choice of size k.

    ``own``: distances of the probe to its own vehicle's other images; ``rivals``: per other
    vehicle, distances to its images. Each gallery is an independent uniform k-subset. The
    own minimum is the r-th smallest own distance with probability C(n−r, k−1)/C(n, k)
    (r = 1 … n), and the probe wins when every rival's minimum is strictly larger.
    """
    own = np.sort(nan_as_inf(own))
    rivals = [nan_as_inf(r) for r in rivals]
    n = len(own)
    if not 1 <= k <= n or any(len(r) < k for r in rivals):
        raise ValueError(f"gallery size {k} needs at least {k} images per vehicle")
    total = 0.0
    for r, a in enumerate(own, start=1):
        p_min = math.comb(n - r, k - 1) / math.comb(n, k)
        if p_min == 0.0 or not np.isfinite(a):
            continue
        p_win = 1.0
        for d in rivals:
            p_win *= _min_above_fraction(d, a, k)
            if p_win == 0.0:
                break
        total += p_min * p_win
    return total


def expected_cmc(own: np.ndarray, rivals: Sequence[np.ndarray], ranks: int = CMC_RANKS) -> np.ndarray:
    """P(true vehicle within the top r), r = 1 … ranks, at gallery size 1, over every choice.

    The own score s is each own distance with equal probability; rival u ranks ahead with
    probability p_u = #(d_u <= s)/n_u (ties ahead), independently, so the number ahead is
    Poisson-binomial (computed by dynamic programming).
    """
    own = nan_as_inf(own)
    rivals = [nan_as_inf(r) for r in rivals]
    out = np.zeros(ranks)
    for s in own:
        ahead = np.zeros(len(rivals) + 1)
        ahead[0] = 1.0
        for d in rivals:
            p = float(np.mean(d <= s))
            ahead[1:] = ahead[1:] * (1 - p) + ahead[:-1] * p
            ahead[0] *= 1 - p
        cum = np.cumsum(ahead)
        out += np.array([cum[min(r, len(cum) - 1)] for r in range(ranks)])
    return out / len(own)


@dataclass
class RecognitionRates:
    """Rates of one method: rank-1 by gallery size, CMC at k = 1, and per-probe detail."""

    rank1_by_gallery_size: dict[int, float]
    cmc_k1: list[float]
    probe_rank1_k1: np.ndarray  # (N,) each probe's rank-1 rate at k = 1
    vehicle_rank1_k1: np.ndarray  # (V,) mean over each vehicle's probes

    def to_json(self) -> dict:
        """Rank-1 per gallery size and the CMC at k = 1, as JSON."""
        return {
            "rank1_by_gallery_size": {str(k): float(v) for k, v in self.rank1_by_gallery_size.items()},
            "cmc_k1": [float(x) for x in self.cmc_k1],
        }


def recognition_rates(
    D: np.ndarray, labels: np.ndarray, gallery_sizes: Sequence[int] | None = None, ranks: int = CMC_RANKS
) -> RecognitionRates:
    """Rates of the protocol from a distance matrix ``D[probe, gallery image]`` (diagonal unused).

    ``gallery_sizes`` defaults to 1 … m−1 with m the fewest images of any vehicle.
    """
    D = np.asarray(D, dtype=np.float64)
    labels = np.asarray(labels)
    N = len(labels)
    if D.shape != (N, N):
        raise ValueError(f"distance matrix is {D.shape}, expected ({N}, {N})")
    vehicles = np.unique(labels)
    m = int(min(np.count_nonzero(labels == v) for v in vehicles))
    ks = list(gallery_sizes) if gallery_sizes is not None else list(range(1, m))
    members = {v: np.flatnonzero(labels == v) for v in vehicles}
    per_k = {k: np.zeros(N) for k in ks}
    cmc = np.zeros((N, ranks))
    for i in range(N):
        own_idx = members[labels[i]][members[labels[i]] != i]
        own = D[i, own_idx]
        rivals = [D[i, members[v]] for v in vehicles if v != labels[i]]
        for k in ks:
            per_k[k][i] = expected_rank1(own, rivals, k)
        cmc[i] = expected_cmc(own, rivals, ranks)
    probe_k1 = per_k[1] if 1 in per_k else cmc[:, 0]
    vehicle_k1 = np.array([probe_k1[members[v]].mean() for v in vehicles])
    return RecognitionRates({k: float(per_k[k].mean()) for k in ks}, cmc.mean(axis=0).tolist(), probe_k1, vehicle_k1)


# --------------------------------------------------------------------------- distances


def comparable_fraction(D: np.ndarray) -> float:
    """Share of (probe, gallery image) pairs, i != j, with a finite distance: the rest had a
    failed fit or too few shared known texels (a method's coverage across views)."""
    D = np.asarray(D, dtype=np.float64)
    off = ~np.eye(len(D), dtype=bool)
    return float(np.isfinite(D[off]).mean()) if off.any() else 0.0


# distances_to(target index i, reference indices js) -> NMD of each reference j relit into i.
DistancesTo = Callable[[int, np.ndarray], np.ndarray]
