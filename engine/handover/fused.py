"""The fused handover score: timing and appearance as log-likelihood ratios learned online.

For a template i (a vehicle entering the downstream camera at ``t_i`` with measured speed
``v_i``) and a candidate j (a vehicle that left the upstream camera at ``t_j``, D metres
before), the evidence that they are the same vehicle is one log-likelihood ratio (natural
log, "nats"), the sum of independent terms:

* **timing**: the residual ``r = log((t_i - t_j) * v / (3.6 * D))`` (0 when the travel time is
  exactly the one the measured speed predicts; ``v`` is the mean of both cameras' measured
  speeds when both have one) is Student-t(mu, sigma) for the same vehicle, with as many
  degrees of freedom as samples stand behind sigma (a spread learned from few vehicles is
  uncertain itself; after many it is the Gaussian N(mu, sigma^2)), and uniform over the
  absolute gate, a width ``log(v_max / v_min)``, for a random one. Worked number: D = 500 m,
  v = 80 km/h predicts 22.5 s; an observed 23.4 s gives r = log(1.04) = 0.039; with
  mu = 0, sigma = 0.04 the Gaussian term is -0.5*(0.039/0.04)^2 - log(0.04*sqrt(2 pi))
  + log(log(130/40)) = -0.48 + 2.30 + 0.17 = +1.99 nats, +1.97 as a t with 30 degrees, and
  log(0.95 * exp(1.97) + 0.05) = +1.93 once 5 % of vehicles may take any time
  (``TIMING_OUTLIER``: one braked or queued), so timing never counts below -3.0 nats. A
  measured speed is one moment's: over the road a fast reading's vehicle drifts towards the
  traffic's speed and takes longer than predicted, a slow one's shorter, so ``r`` is taken
  less its learned trend with the log speed (engine.handover.densities.SpeedTrend, fitted on
  the confident matches; e.g. slope 0.06: at 114 km/h against a traffic mean of 88 km/h the
  residual expected is +0.015).
* **signatures** (stage 1): the D per-direction correlations, Fisher-z transformed
  (``atanh``), are Gaussian with one mean and covariance for same vehicles and another for
  different ones; a direction above the same mean counts as the mean (evidence never falls
  as the likeness rises).
* **re-ranking evidence** (stage 2, only for close calls): the difference of the crops'
  log aspect ratio (height / width: the vehicle's shape, which distance does not change), of
  their log mean grey level (the paint seen through two cameras' lighting: the same-vehicle
  offset is the pair's relative exposure, learned), their grey-level distributions weighed
  by the camera pair's learned photometric response (``grey_map``, engine.handover.
  photometric: the 10-D quantile difference under same- and different-pair Gaussians, nats
  against the pair; one-sided, like the signatures: below a typical same pair's it counts as
  one) and, where both crops are colour, of their chromaticities; each a 1-D
  Student-t with 4 degrees of freedom (``EXTRA_NU``: a crop cut by the frame edge or a lane
  change is no rare event), same versus different.

Every distribution is learned from the data: "different" from all gated pairs seen, "same"
from the confident matches of this camera pair, each starting from a wide prior worth
``PRIOR_WEIGHT`` vehicles (timing: mu = 0, sigma = 0.3, the paper's +-30 % window as one
standard deviation), so a fresh deployment starts wide and tightens as vehicles pass.

"No match" comes from the same model: a template has a partner with probability ``q = pi *
coverage`` (pi learned as the mean posterior of being matched among templates whose partner
was observable; coverage, the chance that the partner left the upstream camera after it began
reporting, is 1 once a pair has run a while) and that partner is any of its N gated
candidates still open alike (not those earlier templates took: with 16 gated and 8 taken,
N = 8, and "no match" is log 2 = 0.7 nats less attractive than over all 16), so the odds of
"i is j" against "i has none" are (pi / N) / (1 - q) times the pair's likelihood ratio (the
partners that passed unseen count for "no match" only): pairing beats "no match" when the
log-likelihood ratio exceeds ``log(N) + log((1 - q) / pi)``, and the cost of "no match" is
minus that. Worked number: N = 20, q = pi = 0.95: a pair needs more than log 20 + log(0.05 /
0.95) = 3.00 - 2.94 = +0.05 nats; at coverage 0.5 (a vehicle predicted at the upstream
camera's start) +2.4. Costs are negated log-likelihood ratios; the
Hungarian method minimises their sum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from engine.core.errors import InputError

from .densities import SIGMA_FLOOR, Gaussian1, GaussianN, SpeedTrend
from .photometric import GreyMap

TIMING_PRIOR_SIGMA = 0.3  # the paper's +-30 % speed window, as one standard deviation of log time
TIMING_PRIOR_WEIGHT = 0.5
Z_CLIP = 0.995  # correlations are clipped to +-0.995 before atanh (|z| <= 2.99)
SAME_Z_PRIOR = (math.atanh(0.8), 0.6)  # prior mean and spread of a same pair's Fisher z
OUTLIER = 0.05  # share of same-vehicle pairs whose appearance looks like a different vehicle's
EXTRA_FEATURES = ("aspect", "level", "grey_map", "chroma_rg", "chroma_bg")
EXTRA_PRIOR = {
    "aspect": (0.0, 0.3),
    "level": (0.0, 1.0),
    "grey_map": (-1.6, 1.0),
    "chroma_rg": (0.0, 0.5),
    "chroma_bg": (0.0, 0.5),
}  # (mean, sigma) of a same pair
# grey_map's: 1.6 nats for the pair (a same pair's quantiles 5 times likelier as same than as not)
ONE_SIDED = ("grey_map",)  # divergences (smaller = more alike), not signed differences
EXTRA_NU = 4.0  # Student-t tails for the crop measurements: a crop cut by the frame edge is no rare event
GATE_TOLERANCE_S = 1e-3  # timestamps are rounded: the absolute gate's bounds get a millisecond
TIMING_OUTLIER = 0.05  # share of same vehicles whose travel time the measured speed does not predict
PI_PRIOR = (4.5, 5.0)  # matched, finalized pseudo-counts: pi starts at 0.9, worth 5 vehicles


def _check_number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def robust(llr: np.ndarray) -> np.ndarray:
    """log((1 - e) * LR + e): the appearance ratio of a same-vehicle model in which a share
    e = ``OUTLIER`` of same pairs looks like different ones (a lane change, glare), so the
    appearance never counts below log(0.05) = -3.0 nats against a pair."""
    x = np.asarray(llr, float)
    a, e = math.log1p(-OUTLIER), math.log(OUTLIER)
    return np.logaddexp(a + x, e) - np.logaddexp(a, e + x)


def pair_extras(a: dict, b: dict, grey_map: GreyMap | None = None) -> dict[str, float]:
    """Stage-2 differences of a template's measurements ``a`` and a candidate's ``b`` (NaN where
    either lacks one): aspect, level and chromaticities as differences; ``grey_map`` = the
    camera pair's ``GreyMap.divergence`` of the log grey-quantile vectors (nats against the
    pair; a fresh ``GreyMap`` when none is given); ``grey_shape`` = log RMS of their difference
    less its own mean (the distribution's shape whatever the exposure; reported, not a model
    term)."""
    out = {f: a.get(f, math.nan) - b.get(f, math.nan) for f in EXTRA_FEATURES if f != "grey_map"}
    qa, qb = a.get("quantiles"), b.get("quantiles")
    out["grey_map"] = (grey_map or GreyMap()).divergence(qa, qb)
    out["grey_shape"] = math.nan
    if qa is not None and qb is not None and len(qa) == len(qb):
        d = np.asarray(qa, float) - np.asarray(qb, float)
        out["grey_shape"] = math.log(max(float(np.sqrt(((d - d.mean()) ** 2).mean())), 1e-4))
    return out


def fisher_z(per_direction: np.ndarray) -> np.ndarray:
    """atanh of correlations clipped to +-0.995: 0.8 -> 1.099, 0.9 -> 1.472."""
    return np.arctanh(np.clip(np.asarray(per_direction, float), -Z_CLIP, Z_CLIP))


# The gate's numbers stay where travel times are finite and steps resolvable: 1,000 km at
# 0.1 km/h is 3.6e7 s (over a year), far inside the times the online matcher accepts.
MAX_DISTANCE_M = 1e6
MIN_SPEED_KMH = 0.1
MAX_SPEED_KMH = 1000.0


@dataclass
class Limits:
    """The absolute gate (kept hard): camera distance in metres, speeds in km/h."""

    distance_m: float = 500.0
    v_min_kmh: float = 40.0
    v_max_kmh: float = 130.0

    def __post_init__(self) -> None:
        for name in ("distance_m", "v_min_kmh", "v_max_kmh"):
            _check_number(getattr(self, name), name.replace("_", " "))
        if not 0 < self.distance_m <= MAX_DISTANCE_M:
            raise InputError(f"camera distance must lie in (0, {MAX_DISTANCE_M:g}] metres, got {self.distance_m:g}")
        if not (MIN_SPEED_KMH <= self.v_min_kmh < self.v_max_kmh <= MAX_SPEED_KMH):
            raise InputError(f"speed limits must satisfy {MIN_SPEED_KMH:g} <= v_min < v_max <= {MAX_SPEED_KMH:g} km/h")

    @property
    def t_min(self) -> float:
        """Shortest plausible travel time, seconds (500 m at 130 km/h: 13.85 s)."""
        return 3.6 * self.distance_m / self.v_max_kmh

    @property
    def t_max(self) -> float:
        """Longest plausible travel time, seconds (500 m at 40 km/h: 45 s)."""
        return 3.6 * self.distance_m / self.v_min_kmh

    def admits(self, dt: float) -> bool:
        """Whether a travel time of ``dt`` seconds lies inside the gate, bounds included with
        ``GATE_TOLERANCE_S`` to spare: cameras round their timestamps, so a vehicle at exactly
        130 km/h over 500 m (13.84615 s) reported to 0.1 ms as 13.8461 s is still inside."""
        return self.t_min - GATE_TOLERANCE_S <= dt <= self.t_max + GATE_TOLERANCE_S


class PairModel:
    """Everything learned for one camera pair: timing, signatures, re-ranking evidence, pi."""

    def __init__(self, directions: int = 4, state: dict | None = None) -> None:
        self.directions = directions
        self.timing = Gaussian1(0.0, TIMING_PRIOR_SIGMA, TIMING_PRIOR_WEIGHT)
        self.same_z = GaussianN(np.full(directions, SAME_Z_PRIOR[0]), SAME_Z_PRIOR[1])
        # "different" needs no prior beyond one pseudo-sample: gated pairs are plentiful
        self.diff_z = GaussianN(np.zeros(directions), 0.5, n0=1.0)
        self.same_x = {f: Gaussian1(*EXTRA_PRIOR[f]) for f in EXTRA_FEATURES}
        self.diff_x = {f: Gaussian1(EXTRA_PRIOR[f][0], 2 * EXTRA_PRIOR[f][1], n0=1.0) for f in EXTRA_FEATURES}
        self.matched, self.finalized = PI_PRIOR
        self.grey_map = GreyMap()
        self.speed = SpeedTrend()  # the timing residual's trend with the measured speed
        if state:
            self._load(state)

    # -- persistence --------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {
            "directions": self.directions,
            "timing": self.timing.to_dict(),
            "same_z": self.same_z.to_dict(),
            "diff_z": self.diff_z.to_dict(),
            "same_x": {k: v.to_dict() for k, v in self.same_x.items()},
            "diff_x": {k: v.to_dict() for k, v in self.diff_x.items()},
            "matched": self.matched,
            "finalized": self.finalized,
            "grey_map": self.grey_map.to_dict(),
            "speed": self.speed.to_dict(),
        }

    def _load(self, s: dict) -> None:
        self.timing = Gaussian1(**s["timing"])
        self.same_z = GaussianN(**s["same_z"])
        self.diff_z = GaussianN(**s["diff_z"])
        # a state stored before a measurement existed keeps that measurement's prior
        self.same_x.update({k: Gaussian1(**v) for k, v in s["same_x"].items() if k in EXTRA_FEATURES})
        self.diff_x.update({k: Gaussian1(**v) for k, v in s["diff_x"].items() if k in EXTRA_FEATURES})
        self.grey_map = GreyMap(s.get("grey_map"))
        self.speed = SpeedTrend(**s.get("speed", {}))
        self.matched, self.finalized = float(s["matched"]), float(s["finalized"])

    # -- evidence -----------------------------------------------------------------------
    @property
    def pi(self) -> float:
        """Probability that a template has a partner among the candidates."""
        return min(max(self.matched / self.finalized, 1e-3), 1 - 1e-3)

    def timing_llr(self, r: np.ndarray, width: float) -> np.ndarray:
        """Log-likelihood ratio of the timing residuals ``r`` (same vs uniform over ``width``),
        through a share ``TIMING_OUTLIER`` of same vehicles whose travel time is anything in the
        gate (one braked, queued or sped up: the measured speed no longer predicts it), so
        timing never counts below log(0.05) = -3.0 nats against a pair, as appearance does."""
        llr = self.timing.logpdf_t(r) + math.log(width)
        return np.logaddexp(math.log1p(-TIMING_OUTLIER) + llr, math.log(TIMING_OUTLIER))

    def signature_llr(self, z: np.ndarray) -> np.ndarray:
        """Log-likelihood ratio of Fisher-z per-direction correlations (..., D); pass the
        appearance total through ``robust``. A direction that correlates better than a typical
        same pair counts as a typical same pair: the two Gaussians' quadratic ratio would
        otherwise call an excellent match unlikely (z = 2.3, r = 0.98, against a same mean of
        1.5 with spread 0.5 loses 2 nats), and evidence must not fall as the likeness rises."""
        mu, _ = self.same_z.params()
        z = np.minimum(np.asarray(z, float), mu)
        return self.same_z.logpdf(z) - self.diff_z.logpdf(z)

    def extra_llr(self, name: str, x: np.ndarray) -> np.ndarray:
        """Log-likelihood ratio of one re-ranking difference (NaN where it is missing -> 0)."""
        x = np.asarray(x, float)
        ok = np.isfinite(x)
        x = np.where(ok, x, 0.0)
        if name in ONE_SIDED:  # a distance below a typical same pair's counts as a typical same pair
            x = np.maximum(x, self.same_x[name].mu)
        out = self.same_x[name].logpdf_t(x, EXTRA_NU) - self.diff_x[name].logpdf_t(x, EXTRA_NU)
        return np.where(ok, out, 0.0)

    def no_match_cost(self, n_gated: np.ndarray, coverage=1.0) -> np.ndarray:
        """Cost of leaving a template with N open gated candidates unmatched: -(log N + log((1 -
        q) / pi)) with q = pi * coverage, the chance its partner passed the upstream camera while
        that camera was reporting (``coverage`` 1 once the pair has run a while; at a recording's
        start a vehicle may have left the upstream camera before it began). Only "no match"
        takes the share pi * (1 - coverage) of partners that passed unseen: a candidate that was
        seen left while the camera reported, and how likely its departure time is for this
        template is the timing term's already, so each pair keeps the prior pi / N. A pair of
        cost c (its negated log-likelihood ratio) is taken over "no match" when c is below this.
        Worked number: pi 0.95, N = 2, coverage 0.26 (a partner predicted 0.55 s before the
        upstream camera's first detection, 0.86 s timing spread): -(log 2 + log(0.753 / 0.95))
        = -0.46 nats; with the coverage in the pairs' prior too it would be -1.81."""
        n = np.maximum(np.asarray(n_gated, float), 1.0)
        q = np.clip(self.pi * np.asarray(coverage, float), 1e-3, 1 - 1e-3)
        return -(np.log(n) + np.log((1 - q) / self.pi))

    # -- learning -----------------------------------------------------------------------
    def learn(self, same: dict, different: dict, n_final: float, p_matched: float) -> None:
        """Add confident matches (``same``: {"r", "z", "w", extras...}) and gated pairs believed
        different (``different``: {"z", extras...}) of finalized templates worth ``n_final``
        (their summed coverage: pi is the partner rate of templates whose partner was observable)."""
        w = np.asarray(same.get("w", []), float)
        if len(w):
            if "x" in same:  # the residuals less the trend they were measured with, and the raw ones
                self.speed.add(same["x"], np.asarray(same["r"], float) + self.speed.trend(same["x"]), w)
            self.timing.add(same["r"], w)
            self.same_z.add(same["z"], w)
            for f in EXTRA_FEATURES:
                x = np.asarray(same.get(f, np.full(len(w), np.nan)), float)
                ok = np.isfinite(x)
                if ok.any():
                    self.same_x[f].add(x[ok], w[ok])
        zd = np.asarray(different.get("z", np.zeros((0, self.directions))), float).reshape(-1, self.directions)
        if len(zd):
            self.diff_z.add(zd)
        for f in EXTRA_FEATURES:
            x = np.asarray(different.get(f, []), float)
            x = x[np.isfinite(x)]
            if len(x):
                self.diff_x[f].add(x)
        self.matched += p_matched
        self.finalized += n_final

    def copy(self) -> PairModel:
        return PairModel(self.directions, self.to_dict())

    def with_window(self, r: np.ndarray, z: np.ndarray, extras: dict, zd: np.ndarray, xd: dict) -> PairModel:
        """A copy that also believes the window's tentative matches (hard EM): residuals ``r``
        of the assigned pairs enter by their robust moments (median and 1.4826 * MAD, so the
        wrong assignments of a cold start do not widen the spread), signatures and stage-2
        differences as samples weighted by how well their timing fits."""
        m = self.copy()
        r = np.asarray(r, float)
        if len(r) >= 3:
            med = float(np.median(r))
            mad = max(1.4826 * float(np.median(np.abs(r - med))), SIGMA_FLOOR)
            n = float(len(r))
            m.timing.n += n
            m.timing.s1 += n * med
            m.timing.s2 += n * (mad * mad + med * med)
            w = np.exp(-0.5 * ((r - med) / mad) ** 2)
            w = w / (w + 0.1)  # ~1 inside 2 MAD, falling off outside
            m.same_z.add(z, w)
            for f in EXTRA_FEATURES:
                x = np.asarray(extras[f], float)
                ok = np.isfinite(x)
                if ok.any():
                    m.same_x[f].add(x[ok], w[ok])
        if len(zd):
            m.diff_z.add(zd)
        for f in EXTRA_FEATURES:
            x = np.asarray(xd[f], float)
            x = x[np.isfinite(x)]
            if len(x):
                m.diff_x[f].add(x)
        return m

    def summary(self) -> dict:
        """The learned figures in plain units, for reports and the API."""
        return {
            "timing_mu": round(self.timing.mu, 5),
            "timing_sigma": round(self.timing.sigma, 5),
            "pi": round(self.pi, 4),
            "confident_matches": round(self.timing.n, 2),
            "level_offset": round(self.same_x["level"].mu, 4),
            "timing_speed_slope": round(self.speed.slope, 4),
        }
