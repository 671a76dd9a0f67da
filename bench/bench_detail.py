"""Detail evidence (engine.evidence.detail): does it tell vehicles apart, alone and fused (#26)?

    .venv/bin/python -m bench.bench_detail [--sets apollo,traffic,cycles] [--workers 1] [--json OUT]

Sets (read in place, never copied): ``apollo`` = apollo-dev/galleries (10 cars x 5),
``traffic`` = apollo-dev/traffic (30 x 5), ``cycles`` = cycles-dev/galleries inside the
manifest's boxes (it has no boxes.json; ``--cycles DIR`` another copy). Each image is
fitted as ``vmatch evaluate recognition`` fits it (engine.evaluation.recognition_eval.fit_gallery,
its FitCache under ``--cache-dir``, the default recipe: template views on) inside the set's
boxes, and the full method's NMD matrix is the evaluation's cached one (computed and cached
when missing). A failed fit never matches.

Printed per set: the ROC AUC of ``detail_distance`` (and of each of its features alone) for
same- against different-vehicle pairs, over all pairs and over the same-vehicle pairs against
the different-vehicle pairs of one true colour (manifest ``body_colour`` within ΔE2000
``SAME_COLOUR_DE``, or a ``same_colour_*`` confuser of the manifest: where colour cannot help),
the colour and NMD cues' AUC on the same pairs, rank-1 of each cue alone at gallery size 1 and
4 (the protocol of engine.evidence.gallery.rank1_by_gallery_size, exact over every choice of
k images; a gallery's distance is its members' least, or median: ``--detail-gallery``), the median ms of
``detail_of`` per fit and µs per ``detail_distance`` (wall; not quiet unless the machine is).

Fused (engine.evidence: cues.cue_matrices, fitting.fit_evidence_model, gallery.gallery_cues,
all called, not changed): a model of nmd + colour + shape ("before") and one with the detail
cue added ("after", the detail cue given to the fitting as one more cue matrix, whose LLR,
gamma and weight it fits like the others), fitted on every image pair of one set and judged on
another, never on the set fitted on: cycles → apollo, cycles → traffic, apollo → cycles.
Judged: rank-1 at gallery size 1 and 4 (gallery cues as engine.evidence.gallery; the detail
cue enters the gallery's cues as the least distance over the members, the best view, or the
median with ``--detail-gallery median``), AUC and EER of the image-pair log-odds at k = 1.
"""

from __future__ import annotations

import itertools
import json
import math
import statistics
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from bench.common import parser, record, run, shared_data, table

SETS = {"apollo": "apollo-dev/galleries", "traffic": "apollo-dev/traffic", "cycles": "cycles-dev/galleries"}
SAME_COLOUR_DE = 10.0
JUDGED = (("cycles", "apollo"), ("cycles", "traffic"), ("apollo", "cycles"))
KS = (1, 4)


def load_set(root: Path, cache_dir: Path, workers: int) -> dict:
    """Fits, labels, same-colour mask and the full-method NMD matrix of one set."""
    from engine.evaluation.recognition_eval import (
        FitCache,
        distance_matrices,
        engine_distances,
        fit_gallery,
        load_boxes,
        load_galleries,
    )

    gallery = load_galleries(root)
    man = json.loads((root / "manifest.json").read_text())
    boxes = load_boxes(gallery) or {r["file"]: tuple(r["bbox"]) for r in man["images"]}
    cache = FitCache(cache_dir)
    out = fit_gallery(gallery, cache, progress="log", boxes=boxes, workers=workers)
    n = len(out.fits)
    key = cache.matrix_key("full", out.keys)
    nmd = cache.get_matrix(key)
    if nmd is None or nmd.shape != (n, n):
        nmd = distance_matrices(n, {"full": engine_distances(out.fits, "full")})[0]["full"]
        cache.put_matrix(key, nmd)
    names = gallery.image_names()
    folder_vid = {r["file"].split("/")[0]: r["vehicle_id"] for r in man["images"]}
    vids = [folder_vid.get(nm.split("/")[0], nm.split("/")[0]) for nm in names]
    return {
        "fits": out.fits,
        "labels": np.array([nm.split("/")[0] for nm in names]),
        "same_colour": same_colour_mask(man, vids),
        "nmd": np.asarray(nmd, np.float64),
    }


def same_colour_mask(man: dict, vids: list[str]) -> np.ndarray:
    """(N, N): image pairs of different vehicles of one true colour (module docstring)."""
    from engine.evidence.colour import delta_e2000
    from engine.photometry.paint import srgb_to_lab

    lab = {v["vehicle_id"]: srgb_to_lab(np.asarray(v["body_colour"]["srgb"], np.float64)) for v in man["vehicles"]}
    L = np.array([lab[v] for v in vids])
    close = delta_e2000(L[:, None, :], L[None, :, :]) < SAME_COLOUR_DE
    groups = set()
    for c in man.get("confusers", []):
        if str(c.get("type", "")).startswith("same_colour"):
            vs = c["vehicles"]
            groups |= {frozenset((a, b)) for a, b in itertools.combinations(vs, 2)}
    conf = np.array([[frozenset((a, b)) in groups for b in vids] for a in vids])
    v = np.array(vids)
    return (close | conf) & (v[:, None] != v[None, :])


def pair_auc(D: np.ndarray, same: np.ndarray, mask: np.ndarray) -> float:
    """ROC AUC of distances D (lower = same) over the pairs i < j in ``mask`` (finite only)."""
    from engine.evaluation.decision_metrics import auc, roc_curve

    iu = np.triu_indices(len(D), 1)
    d, s, m = D[iu], same[iu], mask[iu] & np.isfinite(D[iu])
    if s[m].all() or not s[m].any():
        return math.nan
    return auc(roc_curve(d[m], s[m]))


def rank1(gallery_score, labels: np.ndarray, ks=KS) -> dict[int, float]:
    """Rank-1 per gallery size k: ``gallery_score(members)`` gives (N,) scores (higher = more
    alike) of every probe against the gallery of those image indices; the probe wins when
    its own vehicle's gallery (never holding it) scores strictly highest, averaged exactly
    over every choice of k images per vehicle (as engine.evidence.gallery)."""
    vehicles = np.unique(labels)
    members = {v: np.flatnonzero(labels == v) for v in vehicles}
    out = {}
    for k in ks:
        subsets = {v: list(itertools.combinations(members[v].tolist(), k)) for v in vehicles}
        scores = {v: np.stack([gallery_score(np.array(s)) for s in subsets[v]], axis=1) for v in vehicles}
        per = np.zeros(len(labels))
        for i, u in enumerate(labels):
            cols = [c for c, s in enumerate(subsets[u]) if i not in s]
            if not cols:
                continue
            own = scores[u][i, cols]
            win = np.ones(len(own))
            for v in vehicles:
                if v != u:
                    win *= (scores[v][i][None, :] < own[:, None]).mean(axis=1)
            per[i] = win.mean()
        out[k] = float(per.mean())
    return out


def median_score(D: np.ndarray, how: str = "median"):
    """A distance as a gallery score: minus the median (or the least, ``how="min"``) distance
    over the members, per probe (none known: -inf)."""
    reduce = np.nanmin if how == "min" else np.nanmedian

    def score(members):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # a probe with no known distance
            m = reduce(D[:, members], axis=1)
        return np.where(np.isfinite(m), -m, -np.inf)

    return score


def detail_matrix(fits) -> tuple[np.ndarray, list[float], float]:
    """(N, N) detail distances (NaN for a failed fit), ms per detail_of, µs per distance."""
    from engine.evidence.detail import detail_distance, detail_of

    descs, ms = [], []
    for f in fits:
        if f is None:
            descs.append(None)
            continue
        d = detail_of(f)
        descs.append(d)
        ms.append(d.ms)
    n = len(fits)
    D = np.full((n, n), np.nan)
    t0, pairs = time.perf_counter(), 0
    for a in range(n):
        for b in range(a + 1, n):
            if descs[a] is not None and descs[b] is not None:
                D[a, b] = D[b, a] = detail_distance(descs[a], descs[b])
                pairs += 1
    return D, ms, 1e6 * (time.perf_counter() - t0) / max(pairs, 1)


def cues_of(s: dict, with_detail: bool):
    """The set's N x N cue matrices (engine.evidence.cues), with the detail cue added or not."""
    from engine.evidence.cues import CueMatrices, cue_matrices

    c = cue_matrices(s["fits"], s["fits"], s["nmd"])
    values, rel = dict(c.values), dict(c.reliability)
    values.pop("detail", None)  # once cues.py knows the cue: "before" is without it, "after" this bench's
    rel.pop("detail", None)
    if with_detail:
        values["detail"] = s["detail"]
        rel["detail"] = np.where(np.isfinite(s["detail"]), 1.0, 0.0)
    return CueMatrices(values, rel)


def fit_model(s: dict, with_detail: bool, source: str):
    """The fusion fitted on every pair i < j of set ``s`` (image i relit into j)."""
    from engine.evidence.cues import CueMatrices
    from engine.evidence.fitting import fit_evidence_model

    c = cues_of(s, with_detail)
    i, j = np.triu_indices(len(s["labels"]), 1)
    pc = CueMatrices({k: v[j, i] for k, v in c.values.items()}, {k: r[j, i] for k, r in c.reliability.items()})
    return fit_evidence_model(pc, s["labels"][i] == s["labels"][j], "visible", {"data": source})


def judge(model, s: dict, with_detail: bool, how: str = "median") -> dict:
    """Rank-1 at k = 1, 4 with the gallery cues, AUC and EER of the pair log-odds."""
    from engine.evaluation.decision_metrics import matrix_pairs, verification_rates
    from engine.evidence.gallery import gallery_cues

    c = cues_of(s, with_detail)
    med = median_score(s["detail"], how)

    def score(members):
        g = gallery_cues(model, c, members)
        if with_detail:
            d = -med(members)
            g.values["detail"] = np.where(np.isfinite(d), d, np.nan)[:, None]
            g.reliability["detail"] = np.isfinite(g.values["detail"]).astype(np.float64)
        return model.log_odds(g)[:, 0]

    r1 = rank1(score, s["labels"])
    D = -model.log_odds(c)
    np.fill_diagonal(D, np.nan)
    d, same = matrix_pairs(D, s["labels"])
    v = verification_rates(d, same)
    return {"rank1": r1, "auc": v["auc"], "eer": v["eer"]}


def report_set(name: str, s: dict, how: str = "min") -> dict:
    """The detail cue alone on one set (module docstring)."""
    from engine.evidence.cues import cue_matrices
    from engine.evidence.detail import FEATURES

    D, ms, us = detail_matrix(s["fits"])
    s["detail"] = D
    labels = s["labels"]
    same = labels[:, None] == labels[None, :]
    hard = same | s["same_colour"]
    c = cue_matrices(s["fits"], s["fits"], s["nmd"])
    nmd_sym = np.fmin(c.values["nmd"], c.values["nmd"].T)  # the pair's AUC: either orientation
    rows, out = [], {}
    cols = (("detail", D), ("colour", c.values["colour"]), ("shape", c.values["shape"]), ("nmd", nmd_sym))
    for cue, M in cols:
        a, h = pair_auc(M, same, np.ones_like(same)), pair_auc(M, same, hard)
        r1 = rank1(median_score(c.values["nmd"] if cue == "nmd" else M, how), labels)  # nmd[i, j]: j relit into i
        out[cue] = {"auc": a, "auc_same_colour": h, "rank1": r1}
        rows.append([cue, f"{a:.3f}", f"{h:.3f}"] + [f"{100 * r1[k]:.1f} %" for k in KS])
    feats = feature_aucs(s["fits"], same, hard)
    for f, (a, h) in zip(FEATURES, feats):
        rows.append([f"  detail: {f} alone", f"{a:.3f}", f"{h:.3f}", "", ""])
    n_hard = int(np.triu(s["same_colour"], 1).sum())
    table(
        f"{name}: each cue alone ({len(labels)} images; {n_hard} different-vehicle pairs of one true colour)",
        ["cue", "AUC all pairs", "AUC same colour"] + [f"rank-1 k={k}" for k in KS],
        rows,
    )
    med = statistics.median(ms) if ms else math.nan
    print(f"{name}: detail_of median {med:.0f} ms wall (max {max(ms, default=math.nan):.0f}); {us:.0f} µs a distance")
    out["detail_of_ms"], out["distance_us"] = med, us
    return out


def feature_aucs(fits, same, hard) -> list[tuple[float, float]]:
    """Each feature of the detail cue alone (``detail_distance`` on that one column)."""
    from engine.evidence.detail import FEATURES, detail_distance, detail_of

    descs = [None if f is None else detail_of(f) for f in fits]
    n, res = len(fits), []
    for k in range(len(FEATURES)):
        D = np.full((n, n), np.nan)
        for a in range(n):
            for b in range(a + 1, n):
                if descs[a] is not None and descs[b] is not None:
                    D[a, b] = D[b, a] = detail_distance(descs[a], descs[b], [k])
        res.append((pair_auc(D, same, np.ones_like(same)), pair_auc(D, same, hard)))
    return res


def main() -> int:
    ap = parser(__doc__)
    ap.add_argument("--sets", default="apollo,traffic,cycles")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--cache-dir", type=Path, default=Path("~/.cache/vmatch/fits").expanduser())
    ap.add_argument("--cycles", type=Path, default=None, help="cycles-dev galleries folder (default: the shared one)")
    ap.add_argument("--detail-gallery", choices=("median", "min"), default="min")
    args = ap.parse_args()
    wanted = [s.strip() for s in args.sets.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SETS]
    if bad:
        sys.exit(f"bench_detail: unknown set(s) {', '.join(bad)}; choose from {', '.join(SETS)}")
    data, alone = {}, {}
    for name in wanted:
        root = args.cycles if name == "cycles" and args.cycles else shared_data() / SETS[name]
        data[name] = load_set(root, args.cache_dir, args.workers)
        alone[name] = report_set(name, data[name], args.detail_gallery)
    fused, rows = {}, []
    for src, dst in JUDGED:
        if src not in data or dst not in data:
            continue
        for tag, wd in (("before (nmd+colour+shape)", False), ("after (+detail)", True)):
            m = fit_model(data[src], wd, src)
            r = judge(m, data[dst], wd, args.detail_gallery)
            fused[f"{src}->{dst} {tag}"] = {**r, "weights": {n: c.weight for n, c in m.cues.items()}}
            w = " ".join(f"{n} {c.weight:.2f}" for n, c in m.cues.items())
            rows.append([f"{src} → {dst}", tag] + [f"{100 * r['rank1'][k]:.1f} %" for k in KS])
            rows[-1] += [f"{r['auc']:.3f}", f"{100 * r['eer']:.1f} %", w]
    if rows:
        table(
            "Fused: fitted on one set, judged on another",
            ["fitted → judged", "cues"] + [f"rank-1 k={k}" for k in KS] + ["AUC", "EER", "weights"],
            rows,
        )
    record(alone=alone, fused=fused)
    return 0


if __name__ == "__main__":
    sys.exit(run(main))
