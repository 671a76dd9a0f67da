"""Gallery models: k images of one vehicle scored as one vehicle, and ranking galleries.

A gallery's evidence against a probe (``gallery_log_odds``), per cue:
  * ``nmd``: its best view: the member whose shrunk NMD LLR is highest (the view closest to
    the probe's, as the paper's best-of-gallery NMD);
  * ``colour``: ΔE2000 between the probe's paint and the gallery's robust mean paint
    (``gallery_paint``: members within ``OUTLIER_DE`` (or ``OUTLIER_SPREAD`` times the median
    spread) of the per-channel weighted median, averaged with their reliabilities as
    weights); reliability the probe's times ``1 - prod(1 - r_j)`` over the members kept (more views, surer paint);
  * ``shape``: the reliability-weighted median over the members of the probe's shape
    distance to each (a view whose shape came out wrong is outvoted).
The fused log-odds is the model's (engine.evidence.fusion) over these gallery cues.

``rank1_by_gallery_size`` is the recognition protocol of engine.evaluation.recognition_eval
with the gallery model: every image the probe once, each vehicle's gallery k of its images
(never the probe), the probe recognised when its own vehicle's log-odds is strictly highest,
averaged exactly over every choice of k images per vehicle (independently per vehicle:
``mean_own prod_rival P(rival < own)``; at most ``MAX_SUBSETS`` seeded choices per vehicle).

Worked number: two members of paints L* 90 and 84 (a* = b* = 0), reliabilities 1 and 0.5,
give a gallery paint L* 88 (weights 2 : 1) of reliability 1 - 0 * 0.5 = 1.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from .colour import CUE_KL, delta_e2000
from .cues import CueMatrices, FitEvidence, evidence_matrices, fit_evidence
from .fusion import EvidenceModel, default_evidence

OUTLIER_DE = 10.0
OUTLIER_SPREAD = 3.0
MAX_SUBSETS = 64


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][np.searchsorted(c, 0.5 * c[-1])])


def gallery_paint(labs: np.ndarray, rel: np.ndarray) -> tuple[np.ndarray, float]:
    """A gallery's robust mean paint (module docstring) from its members' Lab (k, 3) and
    reliabilities (k,): (Lab (3,), reliability); NaN and 0 when no member's paint is known."""
    labs, rel = np.asarray(labs, np.float64).reshape(-1, 3), np.asarray(rel, np.float64).ravel()
    ok = np.isfinite(labs).all(axis=1) & (rel > 0)
    if not ok.any():
        return np.full(3, np.nan), 0.0
    L, r = labs[ok], rel[ok]
    med = np.array([_weighted_median(L[:, c], r) for c in range(3)])
    de = delta_e2000(L, med[None, :])
    keep = de <= max(OUTLIER_DE, OUTLIER_SPREAD * float(np.median(de)))
    lab = (L[keep] * r[keep, None]).sum(axis=0) / r[keep].sum()
    return lab, float(1.0 - np.prod(1.0 - r[keep]))


def _weighted_median_rows(values: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of (P, k): the weighted median of the finite values with weight > 0, and the
    weighted mean weight; NaN and 0 where a row has none."""
    P = values.shape[0]
    med, rel = np.full(P, np.nan), np.zeros(P)
    for i in range(P):
        ok = np.isfinite(values[i]) & (weights[i] > 0)
        if ok.any():
            med[i] = _weighted_median(values[i, ok], weights[i, ok])
            rel[i] = float(np.mean(weights[i, ok]))
    return med, rel


def gallery_cues(
    model: EvidenceModel, cues: CueMatrices, probes: Sequence[FitEvidence], enrolled: Sequence[FitEvidence], members
) -> CueMatrices:
    """The gallery-level cues (module docstring) of every probe against one gallery (its
    member columns ``members`` of ``cues``), as (P, 1) matrices."""
    members = np.asarray(members, dtype=np.int64)
    P = cues.shape[0]
    values, rel = {}, {}
    if "nmd" in cues.values:
        v, r = cues.values["nmd"][:, members], cues.reliability["nmd"][:, members]
        nm = model.cues.get("nmd")
        score = nm.shrunk(v, r) if nm is not None else -np.nan_to_num(v, nan=np.inf)
        score = np.where(np.isfinite(v), score, -np.inf)
        best = np.argmax(score, axis=1)
        values["nmd"] = v[np.arange(P), best][:, None]
        rel["nmd"] = r[np.arange(P), best][:, None]
    lab, r_g = gallery_paint(
        np.array([enrolled[j].lab for j in members]), [enrolled[j].paint_reliability for j in members]
    )
    probe_lab = np.array([p.lab for p in probes]).reshape(P, 3)
    with np.errstate(invalid="ignore"):
        values["colour"] = delta_e2000(probe_lab, lab[None, :], CUE_KL).reshape(P, 1)
    chans = {enrolled[j].channels for j in members}
    values["colour"][[p.channels not in chans for p in probes]] = np.nan
    rel["colour"] = (np.array([p.paint_reliability for p in probes]) * r_g)[:, None]
    if "shape" in cues.values:
        med, r = _weighted_median_rows(cues.values["shape"][:, members], cues.reliability["shape"][:, members])
        values["shape"], rel["shape"] = med[:, None], r[:, None]
    for k in values:
        rel[k] = np.where(np.isfinite(values[k]), rel[k], 0.0)
    return CueMatrices(values, rel)


def gallery_log_odds(
    model: EvidenceModel, cues: CueMatrices, probes: Sequence[FitEvidence], enrolled: Sequence[FitEvidence], groups
) -> np.ndarray:
    """(P, G) fused log-odds of every probe against each gallery of ``groups`` (member
    column indices into ``cues`` / ``enrolled``)."""
    cols = [model.log_odds(gallery_cues(model, cues, probes, enrolled, g))[:, 0] for g in groups]
    return np.stack(cols, axis=1) if cols else np.zeros((cues.shape[0], 0))


def _subsets(members: np.ndarray, k: int, rng: np.random.Generator) -> list[tuple]:
    n = len(members)
    if math.comb(n, k) <= MAX_SUBSETS:
        return [tuple(c) for c in itertools.combinations(members.tolist(), k)]
    return [tuple(sorted(rng.choice(members, size=k, replace=False).tolist())) for _ in range(MAX_SUBSETS)]


def rank1_by_gallery_size(
    model: EvidenceModel,
    cues: CueMatrices,
    evidence: Sequence[FitEvidence],
    labels,
    gallery_sizes: Sequence[int] | None = None,
    seed: int = 0,
) -> tuple[dict[int, float], np.ndarray]:
    """Rank-1 rate per gallery size of the gallery model on a set whose every image is both a
    probe and an enrolled image (``cues`` N × N, diagonal unused, ``evidence`` per image),
    with the protocol of the module docstring; also each probe's rate at the smallest k.
    ``gallery_sizes`` defaults to 1 … m−1 (m the fewest images of a vehicle)."""
    labels = np.asarray(labels)
    vehicles = np.unique(labels)
    members = {v: np.flatnonzero(labels == v) for v in vehicles}
    m = min(len(x) for x in members.values())
    ks = list(gallery_sizes) if gallery_sizes is not None else list(range(1, m))
    rng = np.random.default_rng(seed)
    N = len(labels)
    out, first = {}, None
    for k in ks:
        subsets = {v: _subsets(members[v], k, rng) for v in vehicles}
        scores = {v: gallery_log_odds(model, cues, evidence, evidence, subsets[v]) for v in vehicles}
        per_probe = np.zeros(N)
        for i in range(N):
            u = labels[i]
            own_cols = [c for c, s in enumerate(subsets[u]) if i not in s]
            if not own_cols:  # every sampled choice held the probe: draw ones without it
                continue
            own = scores[u][i, own_cols]
            win = np.ones(len(own))
            for v in vehicles:
                if v != u:
                    win *= (scores[v][i][None, :] < own[:, None]).mean(axis=1)
            per_probe[i] = float(win.mean())
        out[k] = float(per_probe.mean())
        if first is None:
            first = per_probe
    return out, first if first is not None else np.zeros(N)


def rank_galleries(
    probe_fit, enrolled: Sequence[tuple], model: EvidenceModel | None = None, nmd=None, method: str = "full"
) -> list[dict]:
    """Galleries ranked for one probe by the gallery model's fused evidence.

    ``enrolled``: ``(image_id, gallery_id, fit)`` per enrolled image; ``nmd`` (E,) the NMD of
    each enrolled fit relit into the probe (None: computed with
    engine.matching.match.nmd_against_many, ``method``). ``model`` defaults to the packaged one
    of the probe's spectrum. Returns, best first, ``{"gallery_id", "image_id" (the best view),
    "nmd", "log_odds", "p_same", "decision", "cues": {name: {"value", "llr"}}}``; ties by
    gallery id."""
    if not enrolled:
        return []
    model = model or default_evidence(probe_fit.spectrum)
    fits = [f for _, _, f in enrolled]
    if nmd is None:
        from engine.matching.match import nmd_against_many

        nmd = nmd_against_many(probe_fit, fits, method)
    probe = [fit_evidence(probe_fit)]
    ev = [fit_evidence(f) for f in fits]
    cues = evidence_matrices(probe, ev, np.asarray(nmd, np.float64).reshape(1, -1))
    groups: dict[str, list[int]] = {}
    for j, (_, gid, _) in enumerate(enrolled):
        groups.setdefault(str(gid), []).append(j)
    ranked = []
    for gid, cols in groups.items():
        g = gallery_cues(model, cues, probe, ev, cols)
        llrs = model.llrs(g)
        lo = float(model.log_odds(g)[0, 0])
        d = cues.values["nmd"][0, cols]
        best = cols[int(np.argmin(np.where(np.isfinite(d), d, np.inf)))]
        p = float(model.p_same(g)[0, 0])
        nb = float(cues.values["nmd"][0, best])
        ranked.append(
            {
                "gallery_id": gid,
                "image_id": enrolled[best][0],
                "nmd": nb if math.isfinite(nb) else None,
                "log_odds": round(lo, 4),
                "p_same": round(p, 4),
                "decision": str(model.decide(p)[0]),
                "cues": {
                    n: {
                        "value": None if not np.isfinite(g.values[n][0, 0]) else float(g.values[n][0, 0]),
                        "llr": round(float(llrs[n][0, 0]), 4),
                    }
                    for n in llrs
                    if n in g.values
                },
            }
        )
    ranked.sort(key=lambda r: (-r["log_odds"], r["gallery_id"]))
    return ranked
