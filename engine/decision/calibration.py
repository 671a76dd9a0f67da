"""Calibration: from (NMD, the two fits' ``confidence``) to ``p_same`` and a decision.

Model (one per comparison method and spectrum; ``MethodCalibration``)::

    p_nmd  = sigmoid(a + b * ln(nmd))                 # what the NMD says when both fits are right
    w      = (c_ref * c_tgt) ** gamma                 # how far the two fits can be trusted
    p_same = w * p_nmd + (1 - w) * prior              # a wrong fit says nothing: back to the prior

``c`` is each fit's ``confidence`` (calibrated: a fit of confidence c has the right azimuth
with probability about c; a fit without one counts as 1), so ``c_ref * c_tgt`` is the chance
that both poses are right and the NMD means what it says; ``gamma >= 1`` (fitted) lets the
data say that a doubtful fit should count for even less. ``prior`` is the share of same
pairs the calibration was made for (0.5: as many same as different pairs). An NMD that is
null or infinite (nothing comparable) gives ``p_same = prior``.

Decision: ``same`` when ``p_same >= same_at``, ``different`` when ``p_same <= different_at``,
``unsure`` in between: a pair whose fits are uncertain has ``p_same`` near the prior and lands
in the unsure band whatever its NMD.

Worked number: a = -8, b = -4, gamma = 1, prior 0.5. NMD 0.135 (ln = -2.0): a + b ln = 0,
p_nmd = 0.5. NMD 0.05 (ln = -3.0): p_nmd = sigmoid(4) = 0.982; with confidences 0.9 and 0.8,
w = 0.72 and p_same = 0.72 * 0.982 + 0.28 * 0.5 = 0.847: "unsure" at same_at = 0.9, although
the same NMD with two sure fits (w = 1) gives 0.982, "same".

The record (JSON, ``Calibration.to_json``; a file, a database row or the packaged default
under ``calibrations/<spectrum>.json``)::

    {"format": "vmatch-calibration-1", "spectrum": "visible", "created_at": "2026-...Z",
     "thresholds": {"same": 0.9, "different": 0.1},
     "methods": {"full": {"a": -8.0, "b": -4.0, "gamma": 1.0, "prior": 0.5}, ...},
     "source": {"data": "...", "pairs": {"same": 80, "different": 80}, ...}}

Visible and nir calibrate apart: a record is for one spectrum, and using it for the other is
an error.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from engine.core.errors import InputError

FORMAT = "vmatch-calibration-1"
DECISIONS = ("same", "different", "unsure")
SPECTRA = ("visible", "nir")
DEFAULT_SAME_AT = 0.9
DEFAULT_DIFFERENT_AT = 0.1
# ln(NMD) is taken of max(NMD, NMD_FLOOR): an NMD of exactly 0 (identical up to scale) is finite.
NMD_FLOOR = 1e-4
GAMMA_RANGE = (1.0, 3.0)
# Ridge on the standardised slope (a unit Gaussian prior): keeps p_same off 0 and 1
# when the development pairs happen to be perfectly separated.
SLOPE_RIDGE = 1.0
PACKAGE_DIR = Path(__file__).resolve().parent / "calibrations"


def _sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x, dtype=np.float64)))


def _confidence(c) -> np.ndarray:
    """Fit confidences as floats in [0, 1]; None / NaN (no confidence known) count as 1."""
    a = np.array([np.nan if v is None else v for v in np.atleast_1d(np.asarray(c, dtype=object))], dtype=np.float64)
    return np.clip(np.where(np.isfinite(a), a, 1.0), 0.0, 1.0)


def _as_nmd(nmd) -> np.ndarray:
    return np.array(
        [np.nan if v is None else v for v in np.atleast_1d(np.asarray(nmd, dtype=object))], dtype=np.float64
    )


@dataclass(frozen=True)
class MethodCalibration:
    """The model of the module docstring for one method: ``a``, ``b`` (on ln NMD), ``gamma``
    and ``prior``."""

    a: float
    b: float
    gamma: float = 1.0
    prior: float = 0.5
    extra: dict = field(default_factory=dict, compare=False)  # what the fit reports (pairs, nmd at p=0.5)

    def p_nmd(self, nmd) -> np.ndarray:
        """sigmoid(a + b ln nmd); NaN where the NMD is missing or infinite."""
        d = _as_nmd(nmd)
        ok = np.isfinite(d)
        out = np.full(d.shape, np.nan)
        out[ok] = _sigmoid(self.a + self.b * np.log(np.maximum(d[ok], NMD_FLOOR)))
        return out

    def p_same(self, nmd, conf_ref=None, conf_tgt=None) -> np.ndarray:
        """p_same per pair (arrays broadcast; None confidences count as 1)."""
        p = self.p_nmd(nmd)
        n = len(p)
        c1 = _confidence([None] * n if conf_ref is None else np.broadcast_to(np.asarray(conf_ref, dtype=object), (n,)))
        c2 = _confidence([None] * n if conf_tgt is None else np.broadcast_to(np.asarray(conf_tgt, dtype=object), (n,)))
        w = (c1 * c2) ** self.gamma
        return np.where(np.isfinite(p), w * np.nan_to_num(p) + (1.0 - w) * self.prior, self.prior)

    @property
    def nmd_at_half(self) -> float | None:
        """The NMD at which p_nmd = 0.5 (exp(-a / b)), None for a flat model."""
        return None if self.b == 0 else float(math.exp(-self.a / self.b))

    def to_json(self) -> dict:
        return {
            "a": round(float(self.a), 6),
            "b": round(float(self.b), 6),
            "gamma": round(float(self.gamma), 4),
            "prior": float(self.prior),
            **self.extra,
        }


@dataclass(frozen=True)
class Calibration:
    """One spectrum's calibration: a model per method, the decision thresholds, provenance."""

    spectrum: str
    methods: dict[str, MethodCalibration]
    same_at: float = DEFAULT_SAME_AT
    different_at: float = DEFAULT_DIFFERENT_AT
    created_at: str = ""
    source: dict = field(default_factory=dict)

    def method(self, name: str) -> MethodCalibration:
        m = self.methods.get(name)
        if m is None:
            raise InputError(
                f"the {self.spectrum} calibration has no model for method {name!r} "
                f"(it has {', '.join(self.methods) or 'none'}); recalibrate with vmatch evaluate "
                f"verification"
            )
        return m

    def decide(self, p) -> np.ndarray:
        """Decision per p_same (see module docstring)."""
        return decide(p, self.same_at, self.different_at)

    def answer(self, nmd, conf_ref=None, conf_tgt=None, method: str = "full") -> dict:
        """``{"p_same", "decision"}`` for one pair."""
        p = float(self.method(method).p_same([nmd], [conf_ref], [conf_tgt])[0])
        return {"p_same": round(p, 4), "decision": str(self.decide(p)[0])}

    def summary(self) -> dict:
        """What an answer says about the calibration that made it."""
        return {
            "spectrum": self.spectrum,
            "created_at": self.created_at,
            "thresholds": {"same": self.same_at, "different": self.different_at},
            "data": self.source.get("data"),
        }

    def to_json(self) -> dict:
        return {
            "format": FORMAT,
            "spectrum": self.spectrum,
            "created_at": self.created_at,
            "thresholds": {"same": self.same_at, "different": self.different_at},
            "methods": {k: m.to_json() for k, m in self.methods.items()},
            "source": dict(self.source),
        }

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1) + "\n"


def now_iso() -> str:
    return datetime.now(UTC).replace(microsecond=0).isoformat().replace("+00:00", "Z")


# --------------------------------------------------------------------------- reading and checking


# The record checks below are shared with engine.evidence.fusion's records (one wording).


def checked_number(obj: dict, key: str, where: str, lo: float = -math.inf, hi: float = math.inf, default=None) -> float:
    """``obj[key]`` (``default`` when absent) as a finite float in [lo, hi], else InputError."""
    v = obj.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        span = "" if (lo, hi) == (-math.inf, math.inf) else f" in [{lo:g}, {hi:g}]"
        raise InputError(f"{where}: '{key}' must be a finite number{span}, got {v!r}")
    return float(v)


def checked_spectrum(obj: dict, expected_spectrum: str | None, where: str) -> str:
    """The record's ``spectrum``; InputError when it is none of SPECTRA or not the one expected."""
    spectrum = obj.get("spectrum")
    if spectrum not in SPECTRA:
        raise InputError(f"{where}: 'spectrum' must be 'visible' or 'nir', got {spectrum!r}")
    if expected_spectrum is not None and spectrum != expected_spectrum:
        raise InputError(
            f"{where} was made for {spectrum} images, not {expected_spectrum}; visible and nir calibrate apart"
        )
    return spectrum


def checked_thresholds(obj: dict, where: str) -> tuple[float, float]:
    """The record's ``thresholds`` as (same_at, different_at), defaults 0.9 and 0.1, different below same."""
    th = obj.get("thresholds", {})
    if not isinstance(th, dict):
        raise InputError(f"{where}: 'thresholds' must be {{'same': p, 'different': p}}")
    same_at = checked_number(th, "same", f"{where}, thresholds", 0, 1, DEFAULT_SAME_AT)
    diff_at = checked_number(th, "different", f"{where}, thresholds", 0, 1, DEFAULT_DIFFERENT_AT)
    if not diff_at < same_at:
        raise InputError(
            f"{where}: the 'different' threshold ({diff_at:g}) must lie below the 'same' one ({same_at:g})"
        )
    return same_at, diff_at


def json_of(text: str | bytes, where: str):
    """Parsed JSON text; InputError "... is not valid JSON" otherwise."""
    try:
        return json.loads(text)
    except (ValueError, UnicodeDecodeError):
        raise InputError(f"{where} is not valid JSON") from None


def decide(p, same_at: float, different_at: float) -> np.ndarray:
    """same / different / unsure per p_same (module docstring)."""
    p = np.atleast_1d(np.asarray(p, dtype=np.float64))
    return np.where(p >= same_at, "same", np.where(p <= different_at, "different", "unsure"))


def parse_calibration(obj, expected_spectrum: str | None = None, where: str = "calibration") -> Calibration:
    """A Calibration from its JSON object, checked field by field (InputError with a sentence
    naming what is wrong). ``expected_spectrum``: refuse a record made for the other spectrum."""
    if not isinstance(obj, dict):
        raise InputError(f"{where} must be a JSON object with 'spectrum', 'methods' and 'thresholds'")
    if obj.get("format", FORMAT) != FORMAT:
        raise InputError(f"{where} has format {obj.get('format')!r}; this vmatch reads {FORMAT!r}")
    spectrum = checked_spectrum(obj, expected_spectrum, where)
    methods = obj.get("methods")
    if not isinstance(methods, dict) or not methods:
        raise InputError(f"{where}: 'methods' must map method names to {{'a', 'b', 'gamma', 'prior'}}")
    out = {}
    for name, m in methods.items():
        w = f"{where}, method {name}"
        if not isinstance(m, dict):
            raise InputError(f"{w} must be an object with 'a', 'b', 'gamma', 'prior'")
        b = checked_number(m, "b", w)
        if b > 0:
            raise InputError(f"{w}: 'b' must be <= 0 (a larger NMD can never make 'same' likelier)")
        extra = {k: v for k, v in m.items() if k not in ("a", "b", "gamma", "prior")}
        out[str(name)] = MethodCalibration(
            checked_number(m, "a", w),
            b,
            checked_number(m, "gamma", w, 0, 10, 1.0),
            checked_number(m, "prior", w, 0.001, 0.999, 0.5),
            extra,
        )
    same_at, diff_at = checked_thresholds(obj, where)
    source = obj.get("source", {})
    created = obj.get("created_at", "")
    return Calibration(spectrum, out, same_at, diff_at, str(created), source if isinstance(source, dict) else {})


def loads_calibration(
    text: str | bytes, expected_spectrum: str | None = None, where: str = "calibration"
) -> Calibration:
    return parse_calibration(json_of(text, where), expected_spectrum, where)


def read_record(path: str | Path, what: str) -> tuple[bytes, str]:
    """The bytes of a record file and the words that name it in errors (``"<what> file
    <path>"``); InputError "... not found" or "cannot read ...". Shared by the calibrations
    and the evidence models (engine.evidence.fusion)."""
    p = Path(path).expanduser()
    where = f"{what} file {p}"
    if not p.is_file():
        raise InputError(f"{where} not found")
    try:
        return p.read_bytes(), where
    except OSError as exc:
        raise InputError(f"cannot read {where}: {exc.strerror}") from None


def load_calibration(path: str | Path, expected_spectrum: str | None = None) -> Calibration:
    """Read and check a calibration file (InputError: missing, unreadable, malformed, other spectrum)."""
    data, where = read_record(path, "calibration")
    return loads_calibration(data, expected_spectrum, where)


@functools.lru_cache(maxsize=4)
def default_calibration(spectrum: str) -> Calibration:
    """The calibration shipped with vmatch for ``spectrum`` (``calibrations/<spectrum>.json``,
    made by ``vmatch evaluate verification`` on our development data; its ``source`` says which)."""
    if spectrum not in SPECTRA:
        raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")
    return load_calibration(PACKAGE_DIR / f"{spectrum}.json", spectrum)


# --------------------------------------------------------------------------- making one


def fit_method_calibration(nmd, conf_ref, conf_tgt, same, prior: float | None = None) -> MethodCalibration:
    """Maximum-likelihood ``a, b, gamma`` of the module's model on labelled pairs (``same``
    True/False), with a unit Gaussian prior on the standardised slope. Pairs whose NMD is
    missing or infinite carry no information on a, b and are left out. ``prior`` defaults to
    the share of same pairs."""
    from scipy.optimize import minimize

    d = _as_nmd(nmd)
    y = np.asarray(same, dtype=bool)
    c = _confidence(conf_ref) * _confidence(conf_tgt)
    ok = np.isfinite(d)
    if prior is None:
        prior = float(np.clip(y.mean(), 0.01, 0.99)) if len(y) else 0.5
    if ok.sum() < 4 or y[ok].all() or not y[ok].any():
        raise InputError("calibration needs at least a few comparable same-vehicle and different-vehicle pairs")
    x = np.log(np.maximum(d[ok], NMD_FLOOR))
    y, c = y[ok].astype(np.float64), c[ok]
    mu, sd = float(x.mean()), float(x.std()) or 1.0
    z = (x - mu) / sd

    def nll(theta):
        alpha, beta, gamma = theta
        w = c**gamma
        p = np.clip(w * _sigmoid(alpha + beta * z) + (1 - w) * prior, 1e-9, 1 - 1e-9)
        return -float(np.sum(y * np.log(p) + (1 - y) * np.log(1 - p))) + 0.5 * SLOPE_RIDGE * beta**2

    res = minimize(nll, np.array([0.0, -1.0, 1.0]), method="L-BFGS-B", bounds=[(-50, 50), (-50, 0), GAMMA_RANGE])
    alpha, beta, gamma = (float(v) for v in res.x)
    b = beta / sd
    a = alpha - b * mu
    return MethodCalibration(a, b, gamma, prior, {"pairs": {"same": int(y.sum()), "different": int(len(y) - y.sum())}})
