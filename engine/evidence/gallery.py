"""Gallery models: k images of one vehicle scored as one vehicle, and ranking galleries.

A gallery's evidence against a probe (``gallery_cues``), per cue:
  * ``nmd``, ``colour`` and ``detail``: each from its best view: the member of the smallest
    distance among those with some reliability (for the NMD the view closest to the probe's,
    the paper's best-of-gallery NMD; for the paint the view whose light and angle made it
    look most like the probe's; for the detail maps the view that saw the same cells),
    with that member's reliability;
  * ``shape``: the reliability-weighted median over the members of the probe's shape
    distance to each (a view whose shape came out wrong is outvoted).
(``GALLERY_RULE``.) Detail from the best view rather than the median, fused rank-1 k = 3, 4
(model fitted on cycles-dev): apollo-dev galleries 83.9 88.0 against 81.6 86.6 %, traffic
46.8 50.5 against 35.8 39.7 %; shape from the best view instead: 84.2 88.4 and 46.1 49.4 %.
The fused log-odds is the model's (engine.evidence.fusion) over these gallery cues.

Why the nearest paint rather than the gallery's mean paint: a paint read from one image
still carries that image's light and viewing angle, so the member seen most like the probe
matches it best. Measured when chosen (the cues of commit 7594cb8, a hard LLR clip),
apollo-dev galleries with boxes, model fitted on cycles-dev, fused rank-1 at k = 1 … 4:
73.1 76.6 81.6 86.3 % with the nearest paint, 73.1 74.4 75.1 75.8 % with the
reliability-weighted robust mean paint; traffic 23.3 27.5 29.8 31.2 against 23.3 26.8 28.0
29.2 % (colour alone at k = 4: 80.9 against 68.4 % on the galleries).

``rank1_by_gallery_size`` is the recognition protocol of engine.evaluation.recognition_eval
with the gallery model: every image the probe once, each vehicle's gallery k of its images
(never the probe), the probe recognised when its own vehicle's log-odds is strictly highest,
averaged exactly over every choice of k images per vehicle (independently per vehicle:
``mean_own prod_rival P(rival < own)``; at most ``MAX_SUBSETS`` seeded choices per vehicle).

Worked number: a probe at ΔE 4 and 12 from a gallery's two members, a rival's one member at
ΔE 6: the gallery's colour is its nearer member's, 4, and it outranks the rival on colour.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np

from .cues import CueMatrices, evidence_matrices, fit_evidence
from .fusion import EvidenceModel, default_evidence

MAX_SUBSETS = 64
# How a gallery's members give one value per cue: "best" (the member of the smallest
# distance) or "median" (the reliability-weighted median of the members' distances).
GALLERY_RULE = {"nmd": "best", "colour": "best", "shape": "median", "detail": "best"}


def _weighted_median(x: np.ndarray, w: np.ndarray) -> float:
    o = np.argsort(x)
    c = np.cumsum(w[o])
    return float(x[o][np.searchsorted(c, 0.5 * c[-1])])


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


def gallery_cues(model: EvidenceModel, cues: CueMatrices, members) -> CueMatrices:
    """The gallery-level cues (module docstring) of every probe against one gallery (its
    member columns ``members`` of ``cues``), as (P, 1) matrices."""
    members = np.asarray(members, dtype=np.int64)
    P = cues.shape[0]
    values, rel = {}, {}
    for name, rule in GALLERY_RULE.items():
        if name not in cues.values:
            continue
        v, r = cues.values[name][:, members], cues.reliability[name][:, members]
        if rule == "median":
            med, mr = _weighted_median_rows(v, r)
            values[name], rel[name] = med[:, None], mr[:, None]
            continue
        best = np.argmin(np.where(np.isfinite(v) & (r > 0), v, np.inf), axis=1)
        values[name] = v[np.arange(P), best][:, None]
        rel[name] = r[np.arange(P), best][:, None]
    for k in values:
        rel[k] = np.where(np.isfinite(values[k]), rel[k], 0.0)
    return CueMatrices(values, rel)


def gallery_log_odds(model: EvidenceModel, cues: CueMatrices, groups) -> np.ndarray:
    """(P, G) fused log-odds of every probe against each gallery of ``groups`` (member
    column indices into ``cues``)."""
    cols = [model.log_odds(gallery_cues(model, cues, g))[:, 0] for g in groups]
    return np.stack(cols, axis=1) if cols else np.zeros((cues.shape[0], 0))


def _subsets(members: np.ndarray, k: int, rng: np.random.Generator) -> list[tuple]:
    n = len(members)
    if math.comb(n, k) <= MAX_SUBSETS:
        return [tuple(c) for c in itertools.combinations(members.tolist(), k)]
    return [tuple(sorted(rng.choice(members, size=k, replace=False).tolist())) for _ in range(MAX_SUBSETS)]


def rank1_by_gallery_size(
    model: EvidenceModel,
    cues: CueMatrices,
    labels,
    gallery_sizes: Sequence[int] | None = None,
    seed: int = 0,
) -> tuple[dict[int, float], np.ndarray]:
    """Rank-1 rate per gallery size of the gallery model on a set whose every image is both a
    probe and an enrolled image (``cues`` N × N, diagonal unused),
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
        scores = {v: gallery_log_odds(model, cues, subsets[v]) for v in vehicles}
        per_probe = np.zeros(N)
        for i in range(N):
            u = labels[i]
            own_cols = [c for c, s in enumerate(subsets[u]) if i not in s]
            if math.comb(len(members[u]), k) <= MAX_SUBSETS:
                own = scores[u][i, own_cols]
            else:  # sampled choices: the probe's own gallery drawn from its other images
                own_sets = _subsets(members[u][members[u] != i], k, rng)
                own = gallery_log_odds(model, cues.rows([i]), own_sets)[0]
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
        g = gallery_cues(model, cues, cols)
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
