"""One calibrated decision from all evidence: each cue a log-likelihood ratio, summed.

Model (``EvidenceModel``, one per spectrum; a ``CueModel`` per cue of engine.evidence.cues)::

    t_c      = ln(max(x, floor_c))   (transform "log")   or   ln(1 + x)   ("log1p")
    z_c      = a_c + b_c * t_c                            # b_c <= 0: a larger distance is never likelier "same"
    llr_c    = clip_c * tanh(z_c / clip_c)
    v_c      = weight_c * r_c ** gamma_c * llr_c          # r_c the pair's reliability of the cue (cues.py)
    shrunk_c = M_c * tanh(v_c / M_c) if v_c > 0 else v_c,  M_c = max_same_c (none: no bound)
    log_odds = logit(prior) + sum_c shrunk_c              # naive Bayes; weight_c < 1 where cues overlap
    p_same   = sigmoid(log_odds)

The soft clip bounds what one cue can say (|llr_c| < clip_c, 6: p 0.9975 alone) and keeps
the order of distances (a hard clip would tie every very small NMD, and a ranking of ties
is a guess). ``max_same_c`` bounds what the cue adds on the "same" side, after its weight:
a paint or a body shape is shared by many vehicles, so agreeing on it is weak evidence of
one vehicle (at most ln(1 / the share of the commonest class)) while disagreeing is strong
evidence of two (engine.evidence.fitting.CLASS_SHARE). The bound comes last so that no
weight lifts agreement past it (a weight 1.31 on a bound 1.20 applied first added 1.58). A missing
cue (NaN value, or reliability 0) contributes 0: it moves nothing from the prior.
``a_c, b_c`` are a logistic fit of the cue alone on balanced same / different pairs (so
``llr_c`` is that cue's log-likelihood ratio), ``gamma_c`` how fast doubt removes it, and
``weight_c`` a joint logistic fit of the shrunk LLRs (engine.evidence.fitting); all fitted on
one development set and judged on another.

Decision as engine.decision.calibration: ``same`` at ``p_same >= same_at`` (0.9), ``different``
at ``<= different_at`` (0.1), ``unsure`` between.

Worked number: nmd cue a = -6, b = -3 (log), NMD 0.0498 (ln = -3.0): a + b t = 3.0, llr =
6 tanh(0.5) = 2.77; reliability 0.8, gamma 1, weight 1: 2.22. Colour cue a = 4, b = -1.5
(log1p), ΔE 30 (ln 31 = 3.434): a + b t = -1.15, llr = -1.14 at reliability 1. log_odds =
0 + 2.22 - 1.14 = 1.08, p_same = 0.747: "unsure"; the NMD alone (p 0.902) would have said "same".
The colour at ΔE 2 instead (ln 3 = 1.099: z = 2.35, llr 2.24) with weight 1.3 and max_same 1.2:
v = 2.91, shrunk = 1.2 tanh(2.43) = 1.18, never above 1.2.

The record (JSON, ``EvidenceModel.to_json``; packaged defaults ``calibrations/<spectrum>.json``)::

    {"format": "vmatch-evidence-1", "spectrum": "visible", "created_at": "2026-...Z",
     "prior": 0.5, "thresholds": {"same": 0.9, "different": 0.1},
     "cues": {"nmd": {"a", "b", "gamma", "weight", "transform", "floor", "clip", "pairs"},
              "colour": {..., "max_same": 1.204}, ...},
     "source": {"data": "...", "pairs": {"same": 80, "different": 700}, ...}}
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from engine.core.errors import InputError
from engine.decision.calibration import (
    DEFAULT_DIFFERENT_AT,
    DEFAULT_SAME_AT,
    SPECTRA,
    checked_number,
    checked_spectrum,
    checked_thresholds,
    decide,
    json_of,
    now_iso,
    read_record,
)

from .cues import CUES, CueMatrices, cue_matrices

FORMAT = "vmatch-evidence-1"
TRANSFORMS = ("log", "log1p")
DEFAULT_CLIP = 6.0  # |llr| of one cue stays below: p 0.9975 from one cue alone
PACKAGE_DIR = Path(__file__).resolve().parent / "calibrations"
_CUE_KEYS = ("a", "b", "gamma", "weight", "transform", "floor", "clip", "max_same")

__all__ = [
    "FORMAT",
    "CueModel",
    "EvidenceModel",
    "parse_evidence",
    "loads_evidence",
    "load_evidence",
    "default_evidence",
    "now_iso",
]


def sigmoid(x):
    return 0.5 * (1.0 + np.tanh(0.5 * np.asarray(x, dtype=np.float64)))


@dataclass(frozen=True)
class CueModel:
    """One cue's monotone LLR model (module docstring)."""

    a: float
    b: float
    gamma: float = 1.0
    weight: float = 1.0
    transform: str = "log"
    floor: float = 1e-4
    clip: float = DEFAULT_CLIP
    max_same: float | None = None  # the bound on the "same" side (None: ``clip``)
    extra: dict = field(default_factory=dict, compare=False)  # what the fit reports (pairs, AUC)

    def t(self, x) -> np.ndarray:
        """The cue's transform of distances ``x`` (NaN stays NaN)."""
        x = np.asarray(x, dtype=np.float64)
        with np.errstate(invalid="ignore", divide="ignore"):
            if self.transform == "log":
                return np.log(np.maximum(x, self.floor))
            return np.log1p(np.maximum(x, 0.0))

    def llr(self, x) -> np.ndarray:
        """The cue's log-likelihood ratio at distances ``x``, before reliability, weight and the
        class bound (``shrunk``); 0 where unknown."""
        z = self.a + self.b * self.t(x)
        known = np.isfinite(z)
        return np.where(known, self.clip * np.tanh(np.where(known, z, 0.0) / self.clip), 0.0)

    def shrunk(self, x, reliability=None) -> np.ndarray:
        """What the cue adds to the log-odds: ``weight * r ** gamma * llr``, its "same" side then
        bounded by ``max_same`` (module docstring); 0 when unknown."""
        r = 1.0 if reliability is None else np.clip(np.nan_to_num(np.asarray(reliability, np.float64)), 0, 1)
        v = self.weight * r**self.gamma * self.llr(x)
        if self.max_same is None:
            return v
        return np.where(v > 0, self.max_same * np.tanh(v / self.max_same), v)

    def to_json(self) -> dict:
        return {
            "a": round(float(self.a), 6),
            "b": round(float(self.b), 6),
            "gamma": round(float(self.gamma), 4),
            "weight": round(float(self.weight), 4),
            "transform": self.transform,
            "floor": float(self.floor),
            "clip": float(self.clip),
            **({} if self.max_same is None else {"max_same": float(self.max_same)}),
            **self.extra,
        }


@dataclass(frozen=True)
class EvidenceModel:
    """One spectrum's evidence model: a ``CueModel`` per cue, the prior, the thresholds and
    where it was fitted (``source``)."""

    spectrum: str
    cues: dict[str, CueModel]
    prior: float = 0.5
    same_at: float = DEFAULT_SAME_AT
    different_at: float = DEFAULT_DIFFERENT_AT
    created_at: str = ""
    source: dict = field(default_factory=dict)

    @classmethod
    def load_default(cls, spectrum: str) -> EvidenceModel:
        """The packaged model of ``spectrum`` (``default_evidence``)."""
        return default_evidence(spectrum)

    def only(self, names) -> EvidenceModel:
        """This model with only the cues ``names`` (the ablation's "each cue alone"); a cue
        alone counts at weight 1 (its own LLR)."""
        keep = [n for n in names if n in self.cues]
        if not keep:
            raise InputError(f"the evidence model has none of the cues {', '.join(names)}")
        solo = len(keep) == 1
        return EvidenceModel(
            self.spectrum,
            {n: (CueModel(**{**self.cues[n].__dict__, "weight": 1.0}) if solo else self.cues[n]) for n in keep},
            self.prior,
            self.same_at,
            self.different_at,
            self.created_at,
            self.source,
        )

    def llrs(self, cues: CueMatrices) -> dict[str, np.ndarray]:
        """Each modelled cue's shrunk LLR over the matrices (0 where the cue is missing)."""
        shape = cues.shape
        return {
            n: (
                m.shrunk(cues.values[n], cues.reliability.get(n))
                if n in cues.values
                else np.zeros(shape, dtype=np.float64)
            )
            for n, m in self.cues.items()
        }

    def log_odds(self, cues: CueMatrices) -> np.ndarray:
        """logit(prior) + the sum of the shrunk LLRs, per pair."""
        base = math.log(self.prior / (1.0 - self.prior))
        return base + sum(self.llrs(cues).values())

    def p_same(self, cues: CueMatrices) -> np.ndarray:
        return sigmoid(self.log_odds(cues))

    def decide(self, p) -> np.ndarray:
        """same / different / unsure per p_same (thresholds as engine.decision.calibration)."""
        return decide(p, self.same_at, self.different_at)

    def answer(self, cues: dict) -> dict:
        """One pair: ``cues`` = ``{name: {"value", "reliability"}}`` (engine.evidence.cues.pair_cues;
        a value None = unknown, a reliability left out = 1) → ``{"p_same", "decision",
        "cues": {name: {"value", "llr"}}}`` (llr: what the cue added to the log-odds)."""
        values = {n: np.array([[np.nan if c.get("value") is None else float(c["value"])]]) for n, c in cues.items()}
        rel = {
            n: np.array([[1.0 if c.get("reliability") is None else float(c["reliability"])]]) for n, c in cues.items()
        }
        m = CueMatrices(values, rel)
        llrs = self.llrs(m)
        p = float(self.p_same(m)[0, 0])
        return {
            "p_same": round(p, 4),
            "decision": str(self.decide(p)[0]),
            "cues": {
                n: {"value": cues[n].get("value") if n in cues else None, "llr": round(float(llrs[n][0, 0]), 4)}
                for n in self.cues
            },
        }

    def answer_fits(self, reference, target, nmd: float | None = None) -> dict:
        """``answer`` of two fits (``nmd`` of the reference relit into the target; None: matched here)."""
        from .cues import pair_cues

        return self.answer(pair_cues(reference, target, nmd))

    def _head(self) -> dict:
        th = {"same": self.same_at, "different": self.different_at}
        return {"format": FORMAT, "spectrum": self.spectrum, "created_at": self.created_at, "thresholds": th}

    def summary(self) -> dict:
        """What an answer says about the model that made it."""
        return {**self._head(), "cues": list(self.cues), "data": self.source.get("data")}

    def to_json(self) -> dict:
        cues = {n: m.to_json() for n, m in self.cues.items()}
        return {**self._head(), "prior": float(self.prior), "cues": cues, "source": dict(self.source)}

    def dumps(self) -> str:
        return json.dumps(self.to_json(), indent=1) + "\n"

    def matrices(self, probes, enrolled, nmd=None) -> np.ndarray:
        """p_same of P probe fits against E enrolled fits (engine.evidence.cues.cue_matrices)."""
        return self.p_same(cue_matrices(probes, enrolled, nmd))


# --------------------------------------------------------------------------- reading and checking


def _parse_cue(name: str, m, where: str) -> CueModel:
    w = f"{where}, cue {name}"
    if name not in CUES:
        raise InputError(f"{where}: unknown cue {name!r}; the cues are {', '.join(CUES)}")
    if not isinstance(m, dict):
        raise InputError(f"{w} must be an object with 'a', 'b' and optionally 'gamma', 'weight', 'transform'")
    b = checked_number(m, "b", w)
    if b > 0:
        raise InputError(f"{w}: 'b' must be <= 0 (a larger distance can never make 'same' likelier)")
    transform = m.get("transform", "log")
    if transform not in TRANSFORMS:
        raise InputError(f"{w}: 'transform' must be one of {', '.join(TRANSFORMS)}, got {transform!r}")
    return CueModel(
        checked_number(m, "a", w),
        b,
        checked_number(m, "gamma", w, 0, 10, 1.0),
        checked_number(m, "weight", w, 0, 10, 1.0),
        transform,
        checked_number(m, "floor", w, 1e-12, 1e6, 1e-4),
        checked_number(m, "clip", w, 0.01, 50, DEFAULT_CLIP),
        None if m.get("max_same") is None else checked_number(m, "max_same", w, 0.01, 50),
        {k: v for k, v in m.items() if k not in _CUE_KEYS},
    )


def parse_evidence(obj, expected_spectrum: str | None = None, where: str = "evidence model") -> EvidenceModel:
    """An EvidenceModel from its JSON object, checked field by field (InputError with a
    sentence naming what is wrong). ``expected_spectrum``: refuse a record of the other spectrum."""
    if not isinstance(obj, dict):
        raise InputError(f"{where} must be a JSON object with 'format', 'spectrum', 'cues' and 'thresholds'")
    if obj.get("format") != FORMAT:
        raise InputError(f"{where} has format {obj.get('format')!r}; this vmatch reads {FORMAT!r}")
    spectrum = checked_spectrum(obj, expected_spectrum, where)
    cues = obj.get("cues")
    if not isinstance(cues, dict) or not cues:
        raise InputError(f"{where}: 'cues' must map cue names ({', '.join(CUES)}) to their models")
    models = {str(n): _parse_cue(str(n), m, where) for n, m in cues.items()}
    prior = checked_number(obj, "prior", where, 0.001, 0.999, 0.5)
    same_at, diff_at = checked_thresholds(obj, where)
    source = obj.get("source", {})
    return EvidenceModel(
        spectrum,
        models,
        prior,
        same_at,
        diff_at,
        str(obj.get("created_at", "")),
        source if isinstance(source, dict) else {},
    )


def loads_evidence(
    text: str | bytes, expected_spectrum: str | None = None, where: str = "evidence model"
) -> EvidenceModel:
    """``parse_evidence`` of JSON text (InputError when it is not JSON)."""
    return parse_evidence(json_of(text, where), expected_spectrum, where)


def load_evidence(path: str | Path, expected_spectrum: str | None = None) -> EvidenceModel:
    """Read and check an evidence model file (InputError: missing, unreadable, malformed, other spectrum)."""
    data, where = read_record(path, "evidence model")
    return loads_evidence(data, expected_spectrum, where)


@functools.lru_cache(maxsize=4)
def default_evidence(spectrum: str) -> EvidenceModel:
    """The model shipped for ``spectrum`` (``calibrations/<spectrum>.json``, made by ``vmatch
    evaluate verification DIR --save-evidence``; its ``source`` names the data)."""
    if spectrum not in SPECTRA:
        raise InputError(f"spectrum must be 'visible' or 'nir', got {spectrum!r}")
    return load_evidence(PACKAGE_DIR / f"{spectrum}.json", spectrum)
