"""The evidence ablation of ``vmatch evaluate recognition|verification``: each cue alone and
the fusion (engine.evidence), beside the paper's methods.

Rows (``EVIDENCE_ROWS``): ``nmd`` (the full method's NMD as an LLR, shrunk by the fits'
confidences), ``colour`` (ΔE2000 of the paints), ``shape`` (engine.evidence.shape) and
``fused`` (every cue of the model, naive Bayes with the model's weights). Each row is scored
through the same evidence model (``--evidence FILE``, default the packaged one of the folder's
spectrum, ``engine/evidence/calibrations/<spectrum>.json``): a cue alone is its own LLR.

Recognition: rank-1 at k = 1 … m−1 with the gallery model (engine.evidence.gallery: the best
view's NMD, the nearest member's paint, the median shape distance; exact over every choice of
k images per vehicle), mAP, AUC and EER of the image-pair log-odds (k = 1).
Verification (the folder's balanced pairs): AUC, EER, ECE, decision error, unsure share, and
``same_colour_pairs``: the different-vehicle pairs of one colour (the manifest's
``same_colour_*`` confusers, or true paints within ``SAME_COLOUR_DE`` ΔE2000) and how many the
row called "same" (the issue asks for none).

``model_fitted_here`` is true when the model's ``source.data`` is this folder: its figures are
then not a fair judgement (fit on one set, judge on another).

Worked number: 10 vehicles of 5 images, k = 4: the probe's own gallery is its 4 other images
(one choice), each rival's one of C(5, 4) = 5 choices; 10 · 4 + … pairs per probe.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from engine.evidence.cues import CUES, CueMatrices, cue_matrices
from engine.evidence.fitting import fit_evidence_model
from engine.evidence.fusion import EvidenceModel
from engine.evidence.gallery import rank1_by_gallery_size

from .decision_metrics import (
    decision_rates,
    expected_calibration_error,
    matrix_pairs,
    mean_average_precision,
    verification_rates,
)
from .plots import pct

EVIDENCE_ROWS = (*CUES, "fused")
SAME_COLOUR_DE = 10.0


def _row_model(model: EvidenceModel, row: str) -> EvidenceModel | None:
    if row == "fused":
        return model
    return model.only([row]) if row in model.cues else None


def fitted_here(model: EvidenceModel, root: Path) -> bool:
    """Whether the model was fitted on the folder ``root`` (its ``source.data``)."""
    data = model.source.get("data")
    try:
        return data is not None and Path(str(data)).resolve() == Path(root).resolve()
    except OSError:
        return False


def set_cues(fits: Sequence, nmd: np.ndarray | None) -> CueMatrices:
    """Every image against every image (``nmd[i, j]``: image j relit into image i)."""
    return cue_matrices(fits, fits, nmd)


def evidence_recognition(model: EvidenceModel, fits: Sequence, labels, nmd: np.ndarray, root: Path) -> dict:
    """The recognition ablation (module docstring) on one set's fits and full-method NMD matrix."""
    labels = np.asarray(labels)
    cues = set_cues(fits, nmd)
    rows = {}
    for row in EVIDENCE_ROWS:
        m = _row_model(model, row)
        if m is None:
            continue
        r1, _ = rank1_by_gallery_size(m, cues, labels)
        D = -m.log_odds(cues)
        np.fill_diagonal(D, np.nan)
        d, same = matrix_pairs(D, labels)
        rows[row] = {
            "rank1_by_gallery_size": {str(k): v for k, v in r1.items()},
            "map": mean_average_precision(D, labels),
            **verification_rates(d, same),
        }
    return {"model": model.summary(), "model_fitted_here": fitted_here(model, root), "rows": rows}


def _pair_cues(cues: CueMatrices, ref: np.ndarray, tgt: np.ndarray) -> CueMatrices:
    return CueMatrices(
        {k: v[tgt, ref] for k, v in cues.values.items()}, {k: r[tgt, ref] for k, r in cues.reliability.items()}
    )


def true_paints(root: Path, vehicle_ids: Sequence[str]) -> tuple[dict[str, np.ndarray], set[frozenset]]:
    """From ``root/manifest.json``: each vehicle's true body paint in CIELAB and the manifest's
    same-colour confuser pairs; empty when there is no manifest."""
    from engine.photometry.paint import srgb_to_lab

    path = Path(root) / "manifest.json"
    if not path.is_file():
        return {}, set()
    try:
        m = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}, set()
    labs = {}
    for v in m.get("vehicles", []):
        srgb = (v.get("body_colour") or {}).get("srgb")
        if v.get("vehicle_id") in vehicle_ids and srgb is not None:
            labs[v["vehicle_id"]] = srgb_to_lab(np.asarray(srgb, np.float64))
    groups = set()
    for c in m.get("confusers", []):
        if str(c.get("type", "")).startswith("same_colour"):
            vs = list(c.get("vehicles", []))
            groups.update(frozenset((a, b)) for i, a in enumerate(vs) for b in vs[i + 1 :])
    return labs, groups


def same_colour_pairs(labels, vehicle_ids: Sequence[str], root: Path) -> tuple[np.ndarray, np.ndarray]:
    """Every different-vehicle image pair (i < j) of one colour (module docstring): (ref, tgt)."""
    from engine.evidence.colour import delta_e2000

    labs, groups = true_paints(root, vehicle_ids)
    labels = np.asarray(labels)
    i, j = np.triu_indices(len(labels), k=1)
    keep = []
    for a, b in zip(i, j):
        va, vb = vehicle_ids[labels[a]], vehicle_ids[labels[b]]
        if va == vb:
            continue
        close = va in labs and vb in labs and float(delta_e2000(labs[va], labs[vb])) < SAME_COLOUR_DE
        keep.append(close or frozenset((va, vb)) in groups)
    diff = labels[i] != labels[j]
    sel = np.zeros(len(i), bool)
    sel[np.flatnonzero(diff)] = keep
    return i[sel], j[sel]


def evidence_verification(
    model: EvidenceModel, fits: Sequence, labels, vehicle_ids, nmd: np.ndarray, pairs, root: Path
) -> dict:
    """The verification ablation on the folder's pairs (``pairs``: engine.evaluation.
    verification_eval.PairSet; ``nmd`` the full method's N × N matrix, NaN where unknown)."""
    cues = set_cues(fits, nmd)
    pc = _pair_cues(cues, pairs.ref, pairs.tgt)
    sr, st = same_colour_pairs(labels, vehicle_ids, root)
    sc = _pair_cues(cues, sr, st)
    rows = {}
    for row in EVIDENCE_ROWS:
        m = _row_model(model, row)
        if m is None:
            continue
        lo = m.log_odds(pc)
        p = m.p_same(pc)
        dec_sc = m.decide(m.p_same(sc)) if len(sr) else np.array([], dtype=str)
        rows[row] = {
            **verification_rates(-lo, pairs.same),
            "ece": expected_calibration_error(p, pairs.same),
            **decision_rates(m.decide(p), pairs.same),
            "same_colour_pairs": {
                "pairs": int(len(sr)),
                "called_same": int((dec_sc == "same").sum()),
                "called_different": int((dec_sc == "different").sum()),
            },
        }
    return {"model": model.summary(), "model_fitted_here": fitted_here(model, root), "rows": rows}


def fit_set_model(fits: Sequence, labels, nmd: np.ndarray, spectrum: str, source: dict, thresholds) -> EvidenceModel:
    """An evidence model fitted on every image pair of one set (i < j: image i the reference
    relit into j, as verification orients them)."""
    labels = np.asarray(labels)
    cues = set_cues(fits, nmd)
    i, j = np.triu_indices(len(labels), k=1)
    return fit_evidence_model(_pair_cues(cues, i, j), labels[i] == labels[j], spectrum, source, thresholds)


# --------------------------------------------------------------------------- the tables


def recognition_table(ev: dict) -> tuple[list[str], list[list[str]]]:
    """Head and rows of the recognition ablation: rank-1 per k, mAP, AUC, EER."""
    rows = ev["rows"]
    ks = sorted({k for r in rows.values() for k in r["rank1_by_gallery_size"]}, key=int)
    head = ["evidence"] + [f"k={k}" for k in ks] + ["mAP", "AUC", "EER"]
    body = [
        [name]
        + [pct(r["rank1_by_gallery_size"][k]) if k in r["rank1_by_gallery_size"] else "n/a" for k in ks]
        + [pct(r["map"]), f"{r['auc']:.3f}", pct(r["eer"])]
        for name, r in rows.items()
    ]
    return head, body


def verification_table(ev: dict) -> tuple[list[str], list[list[str]]]:
    """Head and rows of the verification ablation."""
    head = ["evidence", "AUC", "EER", "ECE", "decision error", "unsure", "same-colour pairs called same"]
    body = [
        [
            name,
            f"{r['auc']:.3f}",
            pct(r["eer"]),
            f"{r['ece']:.3f}",
            pct(r["decision_error"]),
            pct(r["unsure_fraction"]),
            f"{r['same_colour_pairs']['called_same']} / {r['same_colour_pairs']['pairs']}",
        ]
        for name, r in ev["rows"].items()
    ]
    return head, body


def model_line(ev: dict) -> str:
    """One sentence on the model used, and a warning when it was fitted on this folder."""
    m = ev["model"]
    s = f"Evidence model {m['format']} ({m['spectrum']}, cues {', '.join(m['cues'])}) fitted on {m.get('data')}."
    return s + (" It was fitted on this folder: not a fair judgement." if ev.get("model_fitted_here") else "")
