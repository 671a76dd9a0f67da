"""Gaussian densities learned from weighted samples on top of a prior (engine.handover.fused).

``Gaussian1`` (1-D: timing residuals, stage-2 measurements) and ``GaussianN`` (D-dimensional,
full covariance: the per-direction Fisher z of signatures). Each starts from a prior worth
``n0`` pseudo-samples; e.g. a 1-D prior mean 0 worth n0 = 2 and 8 samples of mean 0.05 give
mu = 8 * 0.05 / (2 + 8) = 0.04.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PRIOR_WEIGHT = 2.0  # pseudo-vehicles behind every "same vehicle" prior
SIGMA_FLOOR = 0.005


@dataclass
class Gaussian1:
    """A 1-D Gaussian learned from weighted samples on top of a prior worth ``n0`` samples."""

    mu0: float
    sigma0: float
    n0: float = PRIOR_WEIGHT
    n: float = 0.0
    s1: float = 0.0
    s2: float = 0.0

    @property
    def mu(self) -> float:
        return (self.n0 * self.mu0 + self.s1) / (self.n0 + self.n)

    @property
    def sigma(self) -> float:
        """The spread, blended in log scale: log sigma = (2 n0 log sigma0 + 2 (n - 1) log s) /
        (2 n0 + 2 (n - 1)) with s the samples' unbiased spread (2 (n - 1): the precision of
        log s from n samples; one sample says nothing about a spread). A prior sigma0 = 0.3
        worth n0 = 0.5 and 5 samples of spread 0.04 give exp((1 * log 0.3 + 8 * log 0.04) / 9)
        = 0.050: wide at first, the data's after a few."""
        dof = self.n - 1.0
        if dof <= 1e-9:
            return max(SIGMA_FLOOR, self.sigma0)
        m = self.s1 / self.n
        s2 = max((self.s2 / self.n - m * m) * self.n / dof, SIGMA_FLOOR**2)
        k0, k = 2 * self.n0, 2 * dof
        return max(SIGMA_FLOOR, math.exp((k0 * math.log(self.sigma0) + k * 0.5 * math.log(s2)) / (k0 + k)))

    @property
    def dof(self) -> float:
        """Degrees of freedom behind ``sigma``: the prior's n0 plus n - 1 from the samples."""
        return self.n0 + max(self.n - 1.0, 0.0)

    @property
    def sigma_upper(self) -> float:
        """A spread the data cannot rule out: two standard errors of log sigma above it
        (sigma * exp(2 / sqrt(2 dof))): 0.04 learned from 5 samples (dof 4.5) gives 0.078,
        from 50 samples 0.049."""
        return self.sigma * math.exp(2.0 / math.sqrt(2.0 * self.dof))

    def add(self, x, w=None) -> None:
        x = np.asarray(x, float).ravel()
        w = np.ones_like(x) if w is None else np.asarray(w, float).ravel()
        self.n += float(w.sum())
        self.s1 += float((w * x).sum())
        self.s2 += float((w * x * x).sum())

    def logpdf_t(self, x, nu: float | None = None) -> np.ndarray:
        """The Student-t with ``nu`` (default ``dof``) degrees of freedom and scale ``sigma``: a
        spread learned from few samples is uncertain itself, so its tails are heavier. With
        sigma = 0.02 from 4 samples and n0 = 0.5 (dof 3.5), a residual of 3.5 sigma costs
        6.1 nats below the peak as a Gaussian, 3.4 as this t."""
        s, nu = self.sigma, self.dof if nu is None else nu
        u = (np.asarray(x, float) - self.mu) / s
        c = math.lgamma((nu + 1) / 2) - math.lgamma(nu / 2) - 0.5 * math.log(nu * math.pi) - math.log(s)
        return c - 0.5 * (nu + 1) * np.log1p(u * u / nu)

    def to_dict(self) -> dict:
        return {"mu0": self.mu0, "sigma0": self.sigma0, "n0": self.n0, "n": self.n, "s1": self.s1, "s2": self.s2}


@dataclass
class GaussianN:
    """A D-dimensional Gaussian (full covariance) learned on top of an isotropic prior."""

    mu0: np.ndarray
    sigma0: float
    n0: float = PRIOR_WEIGHT
    n: float = 0.0
    s1: np.ndarray | None = None
    s2: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.mu0 = np.asarray(self.mu0, float)
        d = len(self.mu0)
        self.s1 = np.zeros(d) if self.s1 is None else np.asarray(self.s1, float)
        self.s2 = np.zeros((d, d)) if self.s2 is None else np.asarray(self.s2, float)

    def params(self) -> tuple[np.ndarray, np.ndarray]:
        d = len(self.mu0)
        tot = self.n0 + self.n
        m = (self.n0 * self.mu0 + self.s1) / tot
        dm = self.mu0 - m
        scatter = self.s2 - np.outer(m, self.s1) - np.outer(self.s1, m) + self.n * np.outer(m, m)
        cov = (self.n0 * (self.sigma0**2 * np.eye(d) + np.outer(dm, dm)) + scatter) / tot
        return m, cov + SIGMA_FLOOR**2 * np.eye(d)

    def add(self, X, w=None) -> None:
        X = np.asarray(X, float).reshape(-1, len(self.mu0))
        w = np.ones(len(X)) if w is None else np.asarray(w, float).ravel()
        self.n += float(w.sum())
        self.s1 = self.s1 + (w[:, None] * X).sum(0)
        self.s2 = self.s2 + (w[:, None, None] * X[:, :, None] * X[:, None, :]).sum(0)

    def logpdf(self, X) -> np.ndarray:
        m, cov = self.params()
        X = np.asarray(X, float)
        L = np.linalg.cholesky(cov)
        z = np.linalg.solve(L, (X - m).reshape(-1, len(m)).T).T
        ll = -0.5 * (z * z).sum(1) - np.log(np.diag(L)).sum() - 0.5 * len(m) * math.log(2 * math.pi)
        return ll.reshape(X.shape[:-1])

    def to_dict(self) -> dict:
        return {
            "mu0": self.mu0.tolist(),
            "sigma0": self.sigma0,
            "n0": self.n0,
            "n": self.n,
            "s1": self.s1.tolist(),
            "s2": self.s2.tolist(),
        }


SPEED_TREND_PRIOR = 0.4  # ridge on the slope: 10 pseudo-vehicles of log-speed spread 0.2 at slope 0


@dataclass
class SpeedTrend:
    """How the timing residual r = log(observed / predicted travel time) of a same vehicle
    depends on its measured log speed x: r ~ b * (x - c) + noise. A measured speed is one
    moment's; over the road a vehicle's speed lies nearer the traffic's, so a fast reading
    predicts too short a time (r > 0) and a slow one too long. Weighted least squares on
    the confident matches, the slope shrunk to 0 by ``SPEED_TREND_PRIOR``; ``trend(x)`` is
    what the timing term removes. Worked number: 100 matches of log-speed spread 0.2 (sum of
    squares 4.0) with sum (x - c)(r - rbar) = 0.26 give b = 0.26 / (4.0 + 0.4) = 0.059; at
    114 km/h against c = log(88) the trend is 0.059 * log(114 / 88) = +0.015."""

    n: float = 0.0
    sx: float = 0.0
    sr: float = 0.0
    sxx: float = 0.0
    sxr: float = 0.0

    @property
    def slope(self) -> float:
        if self.n <= 0:
            return 0.0
        vxx = self.sxx - self.sx * self.sx / self.n
        return (self.sxr - self.sx * self.sr / self.n) / (max(vxx, 0.0) + SPEED_TREND_PRIOR)

    def trend(self, x) -> np.ndarray | float:
        """b * (x - c), 0 before any match."""
        if self.n <= 0:
            return 0.0 * np.asarray(x, float)
        return self.slope * (np.asarray(x, float) - self.sx / self.n)

    def add(self, x, r, w) -> None:
        x, r, w = (np.asarray(a, float).ravel() for a in (x, r, w))
        ok = np.isfinite(x) & np.isfinite(r)
        x, r, w = x[ok], r[ok], w[ok]
        self.n += float(w.sum())
        self.sx += float((w * x).sum())
        self.sr += float((w * r).sum())
        self.sxx += float((w * x * x).sum())
        self.sxr += float((w * x * r).sum())

    def to_dict(self) -> dict:
        return {"n": self.n, "sx": self.sx, "sr": self.sr, "sxx": self.sxx, "sxr": self.sxr}
