"""Verification and retrieval metrics: ROC, AUC, EER, TAR at FAR, ECE, mAP (numpy only).

Conventions: a *score* is a distance (NMD; lower = more alike); NaN and +inf count as the
largest distance (never accepted before any finite one). A pair is *accepted* at threshold
t when its distance <= t. FAR = accepted different pairs / different pairs, TAR = accepted
same pairs / same pairs.

Worked numbers: same-pair distances [0.1, 0.3], different-pair distances [0.2, 0.4]:
thresholds 0.1, 0.2, 0.3, 0.4 give (FAR, TAR) = (0, .5), (.5, .5), (.5, 1), (1, 1); AUC = 0.75
(the chance a random same pair scores below a random different one: 3 of 4 orderings);
TAR at FAR 0 = 0.5; EER = 0.5 (where FAR = 1 - TAR on the interpolated curve).
mAP (FastReID): a query whose ranked gallery reads [hit, miss, hit] has
AP = (1/1 + 2/3) / 2 = 0.833.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FAR_TARGETS = (0.01, 0.001)
ECE_BINS = 10


def _distances(d) -> np.ndarray:
    a = np.array(d, dtype=np.float64).reshape(-1)
    a[~np.isfinite(a)] = np.inf
    return a


@dataclass
class Roc:
    """ROC points from (0, 0) to (1, 1), one per distinct threshold, in increasing FAR."""

    far: np.ndarray
    tar: np.ndarray
    thresholds: np.ndarray  # distance accepted at each point (-inf for the (0, 0) start)
    n_same: int
    n_different: int


def roc_curve(distances, same) -> Roc:
    """ROC of distances against labels (``same`` True for same-vehicle pairs); ties of one
    distance are one point (accepted together)."""
    d = _distances(distances)
    y = np.asarray(same, dtype=bool).reshape(-1)
    if d.shape != y.shape:
        raise ValueError("distances and labels differ in length")
    n_s, n_d = int(y.sum()), int((~y).sum())
    if n_s == 0 or n_d == 0:
        raise ValueError("a ROC needs both same and different pairs")
    order = np.argsort(d, kind="stable")
    ds, ys = d[order], y[order]
    last = np.r_[ds[1:] != ds[:-1], True]  # the last index of each tie group
    tp = np.cumsum(ys)[last]
    fp = np.cumsum(~ys)[last]
    th = ds[last]
    return Roc(np.r_[0.0, fp / n_d], np.r_[0.0, tp / n_s], np.r_[-np.inf, th], n_s, n_d)


def auc(roc: Roc) -> float:
    """Area under the ROC (trapezoids: ties count half, as the Mann-Whitney statistic)."""
    return float(np.sum(np.diff(roc.far) * (roc.tar[1:] + roc.tar[:-1]) / 2))


def eer(roc: Roc) -> float:
    """Equal error rate: FAR where FAR = FRR = 1 - TAR, linearly interpolated along the curve."""
    frr = 1.0 - roc.tar
    diff = roc.far - frr  # rises from -1 to +1
    k = int(np.flatnonzero(diff >= 0)[0])
    if k == 0 or diff[k] == 0:
        return float(roc.far[k])
    t = -diff[k - 1] / (diff[k] - diff[k - 1])
    return float(roc.far[k - 1] + t * (roc.far[k] - roc.far[k - 1]))


def tar_at_far(roc: Roc, far: float) -> float:
    """The best TAR at a threshold whose FAR is at most ``far`` (no interpolation: with n
    different pairs FAR moves in steps of 1/n, so below 1/n this is TAR at FAR 0)."""
    ok = roc.far <= far + 1e-12
    return float(roc.tar[ok].max())


def verification_rates(distances, same) -> dict:
    """``{"auc", "eer", "tar_at_far": {"0.01": t, "0.001": t}, "far_resolution"}`` of one method."""
    r = roc_curve(distances, same)
    return {
        "auc": auc(r),
        "eer": eer(r),
        "tar_at_far": {f"{f:g}": tar_at_far(r, f) for f in FAR_TARGETS},
        "far_resolution": 1.0 / r.n_different,
    }


# --------------------------------------------------------------------------- calibration quality


@dataclass
class Reliability:
    """Per bin of p_same (equal width over [0, 1]): pairs, mean p_same, observed same share."""

    edges: np.ndarray
    count: np.ndarray
    mean_p: np.ndarray
    observed: np.ndarray

    def to_json(self) -> dict:
        """The bins as JSON (non-finite values null)."""

        def nz(a):
            return [None if not np.isfinite(v) else round(float(v), 4) for v in a]

        return {
            "edges": [round(float(e), 4) for e in self.edges],
            "count": self.count.tolist(),
            "mean_p": nz(self.mean_p),
            "observed": nz(self.observed),
        }


def _binned(p, same, bins: int, weights):
    """Per equal-width bin of p: pairs, weight, weighted mean p and weighted same share."""
    p = np.clip(np.asarray(p, dtype=np.float64).reshape(-1), 0, 1)
    y = np.asarray(same, dtype=np.float64).reshape(-1)
    w = np.ones_like(p) if weights is None else np.asarray(weights, dtype=np.float64).reshape(-1)
    idx = np.minimum((p * bins).astype(int), bins - 1)
    mass = np.bincount(idx, w, bins)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_p = np.bincount(idx, w * p, bins) / mass
        observed = np.bincount(idx, w * y, bins) / mass
    return np.bincount(idx, minlength=bins), mass, mean_p, observed


def reliability(p, same, bins: int = ECE_BINS, weights=None) -> Reliability:
    """The reliability diagram's numbers; p = 1 falls in the last bin. ``weights`` (one per
    pair, default 1) weigh the pairs: ``count`` stays the number of pairs, ``mean_p`` and
    ``observed`` are weighted means."""
    count, _, mean_p, observed = _binned(p, same, bins, weights)
    return Reliability(np.linspace(0, 1, bins + 1), count, mean_p, observed)


def expected_calibration_error(p, same, bins: int = ECE_BINS, weights=None) -> float:
    """ECE = sum over bins of (pairs in bin / pairs) * |observed same share - mean p_same|
    (with ``weights``: each bin's share of the weight, weighted means). Worked number:
    p = [0.9, 0.9, 0.1, 0.1] for labels [1, 0, 0, 0]: bins 0.1 (observed 0, gap 0.1) and 0.9
    (observed 0.5, gap 0.4): ECE = 0.5 * 0.1 + 0.5 * 0.4 = 0.25."""
    _, mass, mean_p, observed = _binned(p, same, bins, weights)
    total = mass.sum()
    ok = mass > 0
    return float(np.sum(mass[ok] / total * np.abs(observed[ok] - mean_p[ok]))) if total > 0 else float("nan")


def ece_of_a_calibrated_p(p, bins: int = ECE_BINS, draws: int = 400, seed: int = 0) -> float:
    """The ECE a perfectly calibrated ``p`` shows on this many pairs: labels drawn as
    Bernoulli(p), median ECE over ``draws`` draws. ECE is a sum of absolute gaps, so sampling
    noise alone makes it positive: 200 pairs with p spread evenly over 0.2-0.8 give 0.06 (all
    at p = 0.5: 0.025, one bin), 2000 pairs at 0.5 give 0.008. A measured ECE near
    this floor is as calibrated as the number of pairs can show."""
    p = np.clip(np.asarray(p, dtype=np.float64).reshape(-1), 0, 1)
    if not len(p):
        return float("nan")
    rng = np.random.default_rng(seed)
    return float(np.median([expected_calibration_error(p, rng.random(len(p)) < p, bins) for _ in range(draws)]))


def balanced_weights(same) -> np.ndarray:
    """Per pair, 1 / (pairs of its kind): same and different pairs weigh half each, the mix a
    calibration made on as many same as different pairs (prior 0.5) describes. Worked number:
    100 same and 1125 different pairs weigh 0.01 and 0.000889 each. With every pair of a
    folder (not only as many different as same ones), the ECE of a 50/50 calibration is
    measured on more pairs (``balanced_ece``)."""
    y = np.asarray(same, dtype=bool).reshape(-1)
    n_s, n_d = int(y.sum()), int((~y).sum())
    if n_s == 0 or n_d == 0:
        raise ValueError("balanced weights need both same and different pairs")
    return np.where(y, 1.0 / n_s, 1.0 / n_d)


def balanced_ece(p, same, bins: int = ECE_BINS, draws: int = 400, seed: int = 0) -> tuple[float, float]:
    """(ECE with ``balanced_weights``, the same for a perfectly calibrated p): the ECE of a
    calibration made for a 50/50 mix, measured on pairs in any mix (every pair of a folder).
    The floor draws labels as a calibrated p would give them in this mix - p turned to the
    folder's odds, q = p r / (p r + 1 - p) with r = same / different pairs - and weighs each
    draw by its own labels; median of ``draws``. On apollo-dev's 1225 pairs (100 same) the
    floor is about 0.05, against 0.07 on the protocol's 200 pairs."""
    p = np.clip(np.asarray(p, dtype=np.float64).reshape(-1), 0, 1)
    y = np.asarray(same, dtype=bool).reshape(-1)
    ece = expected_calibration_error(p, y, bins, balanced_weights(y))  # raises unless both kinds
    r = y.sum() / (~y).sum()
    q = p * r / (p * r + 1 - p)  # >= min(r, 1) * p > 0 below
    rng = np.random.default_rng(seed)
    floors = []
    for _ in range(draws):
        yy = rng.random(len(p)) < q
        if yy.any() and (~yy).any():
            floors.append(expected_calibration_error(p, yy, bins, balanced_weights(yy)))
    return ece, float(np.median(floors)) if floors else float("nan")


def decision_rates(decisions, same) -> dict:
    """``decision_error`` (pairs called same or different wrongly, over all pairs: the
    contract's), ``decision_error_decided`` (the same errors over the pairs not called
    unsure), ``unsure_fraction``, and both kinds of error counted apart."""
    dec = np.asarray(decisions).reshape(-1)
    y = np.asarray(same, dtype=bool).reshape(-1)
    n = len(y)
    wrong_same = int(np.sum((dec == "same") & ~y))
    wrong_diff = int(np.sum((dec == "different") & y))
    decided = int(np.sum(dec != "unsure"))
    return {
        "decision_error": (wrong_same + wrong_diff) / n if n else float("nan"),
        "decision_error_decided": (wrong_same + wrong_diff) / decided if decided else 0.0,
        "unsure_fraction": float(np.mean(dec == "unsure")) if n else float("nan"),
        "different_called_same": wrong_same,
        "same_called_different": wrong_diff,
    }


# --------------------------------------------------------------------------- retrieval


def mean_average_precision(D: np.ndarray, labels) -> float:
    """mAP as FastReID computes it for multi-shot galleries: every image is a query once, its
    gallery is every other image, ranked by distance (ties: other vehicles first, NaN last);
    AP = mean over the query's true matches of the precision at each match's rank; queries
    with no true match in the gallery are skipped. ``D[query, gallery]``."""
    D = np.asarray(D, dtype=np.float64)
    labels = np.asarray(labels)
    aps = []
    for q in range(len(labels)):
        g = np.flatnonzero(np.arange(len(labels)) != q)
        hit = labels[g] == labels[q]
        if not hit.any():
            continue
        d = _distances(D[q, g])
        order = np.lexsort((hit, d))  # by distance, misses before hits on a tie
        m = hit[order]
        ranks = np.flatnonzero(m) + 1
        aps.append(float(np.mean(np.arange(1, len(ranks) + 1) / ranks)))
    return float(np.mean(aps)) if aps else float("nan")


def matrix_pairs(D: np.ndarray, labels) -> tuple[np.ndarray, np.ndarray]:
    """Every (probe, gallery image) pair i != j of a distance matrix: distances and same labels."""
    D = np.asarray(D, dtype=np.float64)
    labels = np.asarray(labels)
    off = ~np.eye(len(labels), dtype=bool)
    return D[off], (labels[:, None] == labels[None, :])[off]
