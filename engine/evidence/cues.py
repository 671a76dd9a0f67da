"""The cues of a pair of fits, and of a whole gallery set at once (probe × enrolled).

Cues (``CUES``; each a distance, lower = more alike, NaN = not known for the pair):
  * ``nmd``: the full method's NMD (engine.matching.match, template views as the fits have
    them) of the enrolled fit as the reference relit into the probe as the target; given by
    the caller as a matrix (the evaluation's cached matrix) or computed with
    ``nmd_against_many``;
  * ``colour``: ΔE2000 between the two body paints (``engine.evidence.colour``, with its
    cue's lightness factor ``CUE_KL``; NaN across spectra);
  * ``shape``: the distance of the two fits' shape descriptors (``engine.evidence.shape``);
  * ``detail``: the distance of the two fits' detail maps (``engine.evidence.detail``: edges
    and fine reflectance per surface cell of the template).

Reliabilities, in [0, 1], one per cue and pair (``CueMatrices.reliability``): ``nmd`` the
product of the two fits' pose confidences (a failed fit 0, a fit without one 1); ``colour``
the product of the two paints' reliabilities; ``shape`` the product of the two shape
reliabilities (1 for a known descriptor: its per-parameter variances already enter
``shape_distance``); ``detail`` 1 where both maps are known (``detail_distance`` weighs
the cells by the pixels behind them). ``engine.evidence.fusion`` shrinks each cue's log-likelihood ratio toward 0
by its reliability, so a doubtful cue says little and a missing one nothing.

Each fit's evidence (confidence, paint, shape) is computed once and kept in
``fit._cache["evidence"]`` (``fit_evidence``): a matrix over P probes and E enrolled fits then
costs a few array operations over P × E (ΔE2000 vectorised; shape distances per pair).

Worked number: a probe of confidence 0.9 against an enrolled fit of confidence 0.8, paints
Lab (94, -1, -3) and (87, -2, -8) of reliability 1: ``nmd`` reliability 0.72, ``colour``
ΔE2000 = 5.5 of reliability 1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from engine.core.errors import InputError
from engine.evidence.colour import CUE_KL, delta_e2000, paint_of
from engine.evidence.detail import detail_distance, detail_of
from engine.evidence.shape import shape_distance, shape_of

CUES = ("nmd", "colour", "shape", "detail")
# A shape descriptor's own variances already weigh what each view saw (engine.evidence.shape),
# so a known descriptor counts in full.
SHAPE_RELIABILITY = 1.0


@dataclass(frozen=True)
class FitEvidence:
    """What one fit brings to every comparison: pose ``confidence`` (0 for a failed fit, 1
    when none is known), ``lab`` (3,) CIELAB of the body paint (NaN unknown) and its
    ``paint_reliability``, the ``shape`` descriptor (engine.evidence.shape; None unknown)
    and its ``shape_reliability``."""

    confidence: float
    lab: np.ndarray
    paint_reliability: float
    shape: object | None
    shape_reliability: float
    channels: int = 3
    detail: object | None = None


MISSING = FitEvidence(0.0, np.full(3, np.nan), 0.0, None, 0.0)


def _unit(v) -> float:
    """A reliability or confidence as a float in [0, 1]; None / NaN count as 1 (nothing said)."""
    if v is None:
        return 1.0
    v = float(v)
    return 1.0 if not math.isfinite(v) else min(1.0, max(0.0, v))


def fit_evidence(fit) -> FitEvidence:
    """The fit's evidence (module docstring), memoised in ``fit._cache``; a None fit (failed)
    is ``MISSING``."""
    if fit is None:
        return MISSING
    got = fit._cache.get("evidence")
    if got is not None:
        return got
    paint = paint_of(fit)
    try:
        shape = shape_of(fit)
    except InputError:  # no template of the fit shows edges in its crop: no shape to read
        shape = None
    try:
        detail = detail_of(fit)
    except InputError:
        detail = None
    lab = np.asarray(paint.lab, np.float64) if paint.known else np.full(3, np.nan)
    ev = FitEvidence(
        _unit(fit.confidence),
        lab,
        _unit(paint.reliability) if paint.known else 0.0,
        shape,
        0.0 if shape is None else SHAPE_RELIABILITY,
        int(getattr(paint, "channels", fit.channels)),
        detail,
    )
    fit._cache["evidence"] = ev
    return ev


@dataclass
class CueMatrices:
    """Cue values and reliabilities, ``values[name]`` and ``reliability[name]`` of shape
    (P, E) for P probes and E enrolled fits; a value is NaN where the cue is not known."""

    values: dict[str, np.ndarray]
    reliability: dict[str, np.ndarray]

    @property
    def shape(self) -> tuple[int, int]:
        return next(iter(self.values.values())).shape

    def pair(self, i: int, j: int) -> dict[str, dict]:
        """One pair's cues: ``{name: {"value", "reliability"}}`` (value None when unknown)."""
        out = {}
        for name, v in self.values.items():
            x = float(v[i, j])
            out[name] = {"value": x if math.isfinite(x) else None, "reliability": float(self.reliability[name][i, j])}
        return out

    def rows(self, idx) -> CueMatrices:
        """The probes ``idx`` only."""
        return CueMatrices(
            {k: v[idx] for k, v in self.values.items()}, {k: r[idx] for k, r in self.reliability.items()}
        )


def _pair_matrix(probes, enrolled, attr: str, distance) -> np.ndarray:
    """``distance`` of every probe's and enrolled fit's ``attr`` descriptor (NaN where either is None)."""
    out = np.full((len(probes), len(enrolled)), np.nan)
    for i, p in enumerate(probes):
        a = getattr(p, attr)
        if a is None:
            continue
        for j, e in enumerate(enrolled):
            b = getattr(e, attr)
            if b is not None:
                out[i, j] = distance(a, b)
    return out


def evidence_matrices(
    probes: Sequence[FitEvidence], enrolled: Sequence[FitEvidence], nmd: np.ndarray | None = None
) -> CueMatrices:
    """Cue matrices from the fits' evidence (``fit_evidence``) and the NMD matrix ``nmd`` (P, E)
    (None: the ``nmd`` cue is left out)."""
    P, E = len(probes), len(enrolled)
    conf_p = np.array([p.confidence for p in probes])
    conf_e = np.array([e.confidence for e in enrolled])
    lab_p = np.array([p.lab for p in probes]).reshape(P, 3)
    lab_e = np.array([e.lab for e in enrolled]).reshape(E, 3)
    values, rel = {}, {}
    if nmd is not None:
        d = np.asarray(nmd, np.float64)
        if d.shape != (P, E):
            raise ValueError(f"the NMD matrix is {d.shape}, expected ({P}, {E})")
        values["nmd"] = np.where(np.isfinite(d), d, np.nan)
        rel["nmd"] = np.outer(conf_p, conf_e)
    with np.errstate(invalid="ignore"):
        values["colour"] = delta_e2000(lab_p[:, None, :], lab_e[None, :, :], CUE_KL).reshape(P, E)
    other = np.not_equal.outer([p.channels for p in probes], [e.channels for e in enrolled])
    values["colour"][other] = np.nan
    rel["colour"] = np.outer([p.paint_reliability for p in probes], [e.paint_reliability for e in enrolled])
    values["shape"] = _pair_matrix(probes, enrolled, "shape", shape_distance)
    rel["shape"] = np.outer([p.shape_reliability for p in probes], [e.shape_reliability for e in enrolled])
    values["detail"] = _pair_matrix(probes, enrolled, "detail", detail_distance)
    rel["detail"] = np.ones((P, E))
    for k in values:
        rel[k] = np.where(np.isfinite(values[k]), rel[k], 0.0)
    return CueMatrices(values, rel)


def cue_matrices(probes: Sequence, enrolled: Sequence, nmd: np.ndarray | None = None) -> CueMatrices:
    """Cue matrices of P probe fits against E enrolled fits (None = a failed fit: every cue
    missing). ``nmd`` (P, E): ``nmd[i, j]`` the NMD of enrolled j relit into probe i."""
    return evidence_matrices([fit_evidence(f) for f in probes], [fit_evidence(f) for f in enrolled], nmd)


def pair_cues(reference, target, nmd: float | None = None) -> dict[str, dict]:
    """One pair's cues, ``{name: {"value", "reliability"}}``; ``nmd`` of the reference relit
    into the target (None: computed with engine.matching.match.match_fits)."""
    if nmd is None and reference is not None and target is not None:
        from engine.matching.match import match_fits

        nmd = match_fits(reference, target).nmd
    d = np.array([[np.nan if nmd is None else float(nmd)]])
    return cue_matrices([target], [reference], d).pair(0, 0)
