"""The fused method on a whole handover (``vmatch handover DIR``, ``POST /v1/handover``).

The batch run *is* the online run (engine.handover.online) fed every sighting and flushed, so
the first vehicles are matched with the wide prior and the later ones with what the camera
pair has taught it - exactly what a stream of the same events gives. The output is the
contract's ``{"assignments": [{"template", "candidate", "score"}], "unmatched": [ids]}``
(``score`` = the paper's signature score of the pair, so it reads as before), each assignment
also carrying ``cost`` (negated log-likelihood ratio, nats), ``confidence`` (posterior of the
pair, 0-1), ``stage`` (1 = timing and signatures decided, 2 = a close call or one the re-rank
moved) and ``evidence`` (engine.handover.evidence: timing residual and z, nats of timing,
signatures and each stage-2 measurement, the margin to the runner-up; e.g. ``{"timing_z":
0.98, "signature_nats": 1.6, "rerank": {"grey_map": 1.2}, "margin_nats": 4.1, ...}``); a
``"fused"`` block reports how often each stage decided, the learned timing spread and the
unmatched templates' evidence (their best declined pair).

Stage-2 measurements of a crop (``crop_extras``): ``aspect`` = log(height / width), e.g. a
120 x 96 px crop (w x h) gives log(0.8) = -0.223; ``level`` = log of the mean of the vertical
signature (the crop's mean grey, known from signatures alone); ``chroma_rg`` and
``chroma_bg`` = log(mean R / mean G) and log(mean B / mean G) of a colour crop (absent for
grey crops).
"""

from __future__ import annotations

import math

import numpy as np

from .fused import Limits
from .online import PairMatcher, Sighting
from .signatures import to_grey

LEVEL_EPS = 1e-3


def signature_level(signature: np.ndarray) -> float:
    """log(mean of the vertical signature + 0.001): the crop's mean grey in log units (a
    signature of grey means lies in [0, 1]; one below 0, not a grey mean, counts as black)."""
    return float(math.log(max(float(np.mean(signature[0])), 0.0) + LEVEL_EPS))


QUANTILES = np.linspace(0.05, 0.95, 10)


def grey_quantiles(grey: np.ndarray) -> list[float]:
    """log(q + 0.01) of the crop's grey levels at 5 %, 15 %, ..., 95 % (10 values, any scale)."""
    g = np.asarray(grey, np.float64)
    if g.max() > 1.0:
        g = g / 255.0
    return [float(x) for x in np.log(np.quantile(g, QUANTILES) + 0.01)]


def crop_extras(image: np.ndarray | None, signature: np.ndarray, size_px=None) -> dict:
    """Stage-2 measurements from the crop (any of them may be missing: NaN)."""
    out = {"aspect": math.nan, "level": signature_level(signature), "chroma_rg": math.nan, "chroma_bg": math.nan}
    if size_px is not None:
        w, h = size_px
        out["aspect"] = math.log(h / w)
    if image is not None:
        a = np.asarray(image)
        out["aspect"] = math.log(a.shape[0] / a.shape[1])
        out["quantiles"] = grey_quantiles(to_grey(a))
        if a.ndim == 3 and a.shape[2] == 3:
            m = a.reshape(-1, 3).astype(np.float64).mean(0) + LEVEL_EPS * (255 if a.dtype == np.uint8 else 1)
            if not (np.allclose(a[..., 0], a[..., 1]) and np.allclose(a[..., 1], a[..., 2])):
                out["chroma_rg"] = float(math.log(m[0] / m[1]))
                out["chroma_bg"] = float(math.log(m[2] / m[1]))
    return out


def fused_handover(
    templates: list[Sighting],
    candidates: list[Sighting],
    limits: Limits,
    directions: int = 4,
    rerank: bool = True,
    step_s: float = 1.0,
) -> dict:
    """Match ``templates`` (downstream) to ``candidates`` (upstream) with the online fused method."""
    pm = PairMatcher(limits, directions, step_s, rerank=rerank)
    for c in sorted(candidates, key=lambda s: (s.t, s.id)):
        pm.add_candidate(c)
    for t in sorted(templates, key=lambda s: (s.t, s.id)):
        pm.add_template(t)
    decisions = pm.flush()
    decisions.sort(key=lambda d: (d.t, d.template))
    n = max(len(decisions), 1)
    return {
        "assignments": [
            {
                "template": d.template,
                "candidate": d.candidate,
                "score": round(d.score, 6),
                "cost": round(d.cost, 4),
                "confidence": round(d.confidence, 4),
                "stage": d.stage,
                "evidence": d.evidence,
            }
            for d in decisions
            if d.candidate is not None
        ],
        "unmatched": [d.template for d in decisions if d.candidate is None],
        "fused": {
            "order": [d.template for d in decisions],
            "stages": {
                "stage1": pm.stats["stage1"],
                "stage2": pm.stats["stage2"],
                "stage2_changed": pm.stats["stage2_changed"],
                "stage1_share": round(pm.stats["stage1"] / n, 4),
            },
            "unmatched_evidence": {d.template: d.evidence for d in decisions if d.candidate is None},
            "model": pm.model.summary(),
        },
    }


METHODS = ("fused", "jelaca")


def vehicles_to_sightings(vehicles, signatures: np.ndarray, images=None, sizes=None) -> list[Sighting]:
    """engine.handover.assignment.Vehicle records + their (n, D, N) signatures -> Sightings.
    ``images[k]`` (colour or grey crop) or ``sizes[k]`` ((w, h) pixels) give the shape cue."""
    out = []
    for k, v in enumerate(vehicles):
        img = images[k] if images is not None else None
        size = sizes[k] if sizes is not None else None
        out.append(
            Sighting(
                v.id,
                float(v.time),
                float(v.speed_kmh),
                np.asarray(signatures[k], np.float32),
                crop_extras(img, signatures[k], size),
            )
        )
    return out


def handover_folder(
    root,
    method: str = "fused",
    directions: int = 4,
    camera_distance_m: float | None = None,
    v_min_kmh: float = 40.0,
    v_max_kmh: float = 130.0,
    speed_tolerance: float = 0.3,
    rerank: bool = True,
) -> dict:
    """``vmatch handover DIR [--method fused|jelaca]``: the paper's gate (``jelaca``, unchanged:
    engine.handover.assignment.handover_dir) or the fused online method (the default; it keeps
    the absolute speed limits and replaces the relative tolerance by the learned timing model)."""
    from engine.core.errors import InputError

    from .assignment import handover_dir, load_handover_dir
    from .signatures import directions_for

    if method not in METHODS:
        raise InputError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "jelaca":
        return handover_dir(root, directions, camera_distance_m, v_min_kmh, v_max_kmh, speed_tolerance)
    directions_for(directions)
    hs = load_handover_dir(root)
    limits = Limits(hs.camera_distance_m if camera_distance_m is None else camera_distance_m, v_min_kmh, v_max_kmh)
    templates, candidates = folder_sightings(hs, directions)
    return fused_handover(templates, candidates, limits, directions, rerank)


def folder_sightings(hs, directions: int = 4) -> tuple[list[Sighting], list[Sighting]]:
    """The templates' and candidates' Sightings of a loaded handover folder
    (``engine.handover.assignment.load_handover_dir``): signatures and crop measurements."""
    from engine.core.imageio import read_image

    from .assignment import signatures_of

    sides = []
    for vs in (hs.templates, hs.candidates):
        imgs = [read_image(v.path, "visible", min_side=8) for v in vs]
        sides.append(vehicles_to_sightings(vs, signatures_of(vs)[:, :directions], imgs))
    return sides[0], sides[1]
