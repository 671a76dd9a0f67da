"""Tunnel handover: timing gates and the Hungarian assignment of cam2 vehicles to cam1 vehicles.

A *template* is a vehicle entering camera n (cam2) at ``t_enter`` with a measured speed; a
*candidate* is a vehicle that left camera n-1 (cam1) at ``t_exit``. With the cameras D metres
apart, a candidate implies the speed ``v = 3.6 * D / (t_enter - t_exit)`` km/h. It is kept when
``v_min <= v <= v_max`` (the absolute gate, i.e. it left between t_enter - D/v_min and
t_enter - D/v_max) and, when ``speed_tolerance`` > 0, when ``|v - speed| <= tolerance * speed``
(0.3 = +-30 % of the template's measured speed; 0 turns that gate off). Worked number: D = 500 m,
t_enter - t_exit = 22.5 s gives v = 80 km/h, inside [40, 130] and within 30 % of a measured 90.

The assignment maximises the summed score over kept pairs with ``linear_sum_assignment``; every
template also has a private "no match" column, so a template whose candidates are all gated
out (or all "different") stays unmatched instead of taking a bad partner.

Folder layout (the contract's): ``DIR/cam1/<id>.png`` candidates, ``DIR/cam2/<id>.png``
templates, ``DIR/timing.json`` and optionally ``DIR/truth.json`` (evaluation only). Ids are
labels and never used for matching.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from engine.core.errors import InputError
from engine.core.imageio import read_image

from .signatures import MIN_CROP_SIDE, compute_signatures, directions_for, match_vehicles, to_grey

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".webp")


@dataclass(frozen=True)
class Gate:
    """Timing gate parameters (metres, km/h, relative tolerance)."""

    camera_distance_m: float = 500.0
    v_min_kmh: float = 40.0
    v_max_kmh: float = 130.0
    speed_tolerance: float = 0.3

    def __post_init__(self) -> None:
        vals = {
            "camera distance": self.camera_distance_m,
            "v_min": self.v_min_kmh,
            "v_max": self.v_max_kmh,
            "speed tolerance": self.speed_tolerance,
        }
        for name, v in vals.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise InputError(f"{name} must be a finite number, got {v!r}")
        if self.camera_distance_m <= 0:
            raise InputError("camera distance must be positive")
        if self.v_min_kmh <= 0 or self.v_max_kmh <= self.v_min_kmh:
            raise InputError("speed limits must satisfy 0 < v_min < v_max")
        if not 0 <= self.speed_tolerance < 10:
            raise InputError("speed tolerance must lie in [0, 10) (0.3 = +-30 %, 0 = off)")

    def implied_speed(self, t_enter: np.ndarray, t_exit: np.ndarray) -> np.ndarray:
        """Speed (km/h) each candidate implies for each template: (T,), (C,) -> (T, C); NaN when
        the candidate did not leave before the template entered."""
        dt = np.asarray(t_enter, float)[:, None] - np.asarray(t_exit, float)[None, :]
        with np.errstate(divide="ignore", invalid="ignore"):
            v = 3.6 * self.camera_distance_m / dt
        return np.where(dt > 0, v, np.nan)

    def mask(self, t_enter, speed_kmh, t_exit) -> np.ndarray:
        """Boolean (T, C): the pairs that pass both gates."""
        v = self.implied_speed(t_enter, t_exit)
        with np.errstate(invalid="ignore"):
            ok = (v >= self.v_min_kmh) & (v <= self.v_max_kmh)
            if self.speed_tolerance > 0:
                s = np.asarray(speed_kmh, float)[:, None]
                ok &= np.abs(v - s) <= self.speed_tolerance * s
        return ok


@dataclass
class Assignment:
    """Result of one assignment: index pairs into the template/candidate lists plus scores."""

    pairs: list[tuple[int, int, float]]
    unmatched: list[int]


def assign(score: np.ndarray, feasible: np.ndarray, no_match_cost: float = 0.0) -> Assignment:
    """Maximise the summed ``score`` over ``feasible`` pairs, one candidate per template at most.

    Cost matrix: [-score (inf where infeasible) | no_match_cost on T dummy columns]; the dummy
    columns make every row assignable, so an all-infeasible row is simply unmatched. With
    ``no_match_cost`` = 0 a pair is taken only when its score is positive; a very large value
    first maximises the number of matched templates (the baselines use that).
    """
    score = np.asarray(score, float)
    feasible = np.asarray(feasible, bool) & np.isfinite(score)
    nT, nC = score.shape
    if nT == 0:
        return Assignment([], [])
    cost = np.full((nT, nC + nT), no_match_cost, float)
    big = no_match_cost + 1.0 + (np.abs(score[feasible]).max() if feasible.any() else 0.0)
    # A finite "forbidden" cost above the dummy keeps the solver's problem always feasible.
    cost[:, :nC] = np.where(feasible, -score, big + 1e6)
    rows, cols = linear_sum_assignment(cost)
    pairs, unmatched = [], []
    for r, c in zip(rows, cols):
        if c < nC and feasible[r, c] and -score[r, c] < no_match_cost:
            pairs.append((int(r), int(c), float(score[r, c])))
        else:
            unmatched.append(int(r))
    return Assignment(sorted(pairs), sorted(unmatched))


@dataclass
class Vehicle:
    """One observation: id label, image crop path (or array), timing."""

    id: str
    time: float  # t_enter_cam2 for templates, t_exit_cam1 for candidates
    speed_kmh: float = float("nan")  # templates only
    path: Path | None = None
    signature: np.ndarray | None = None


@dataclass
class HandoverSet:
    """A handover folder loaded: templates (cam2), candidates (cam1), gate distance, truth."""

    root: Path
    templates: list[Vehicle]
    candidates: list[Vehicle]
    camera_distance_m: float
    truth: dict[str, str | None] = field(default_factory=dict)


def _number(v, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f"{what} must be a finite number, got {v!r}")
    return float(v)


def _image_files(folder: Path) -> dict[str, Path]:
    if not folder.is_dir():
        raise InputError(f"handover folder needs a sub-folder {folder.name}/ ({folder} is missing)")
    files = {p.stem: p for p in sorted(folder.iterdir()) if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()}
    return files


def load_handover_dir(root) -> HandoverSet:
    """Read DIR/cam1, DIR/cam2, DIR/timing.json (and DIR/truth.json); InputError on bad input."""
    root = Path(root)
    if not root.is_dir():
        raise InputError(f"handover folder not found: {root}")
    cam1, cam2 = _image_files(root / "cam1"), _image_files(root / "cam2")
    if not cam2:
        raise InputError(f"{root / 'cam2'} holds no images (png, jpg, bmp, webp)")
    tpath = root / "timing.json"
    if not tpath.is_file():
        raise InputError(f"handover folder needs timing.json ({tpath} is missing)")
    try:
        timing = json.loads(tpath.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise InputError(f"{tpath} is not valid JSON") from None
    dist, vehicles = parse_timing(timing, str(tpath))
    templates, candidates = [], []
    for vid, p in cam2.items():
        rec = vehicles.get(vid)
        if rec is None or "t_enter_cam2" not in rec or "speed_kmh_cam2" not in rec:
            raise InputError(f"{tpath} has no t_enter_cam2 and speed_kmh_cam2 for cam2 vehicle {vid!r}")
        templates.append(
            Vehicle(
                vid,
                _number(rec["t_enter_cam2"], f"t_enter_cam2 of {vid!r}"),
                _number(rec["speed_kmh_cam2"], f"speed_kmh_cam2 of {vid!r}"),
                p,
            )
        )
        if templates[-1].speed_kmh <= 0:
            raise InputError(f"speed_kmh_cam2 of {vid!r} must be positive")
    for vid, p in cam1.items():
        rec = vehicles.get(vid)
        if rec is None or "t_exit_cam1" not in rec:
            raise InputError(f"{tpath} has no t_exit_cam1 for cam1 vehicle {vid!r}")
        candidates.append(Vehicle(vid, _number(rec["t_exit_cam1"], f"t_exit_cam1 of {vid!r}"), path=p))
    truth = load_truth(root, [t.id for t in templates], set(cam1))
    return HandoverSet(root, templates, candidates, dist, truth)


def parse_timing(timing, where: str = "timing.json") -> tuple[float, dict]:
    """Validate the timing JSON object: returns (camera_distance_m, vehicles dict)."""
    if not isinstance(timing, dict) or not isinstance(timing.get("vehicles"), dict):
        raise InputError(f"{where} must be an object with 'camera_distance_m' and 'vehicles'")
    dist = _number(timing.get("camera_distance_m", 500), f"camera_distance_m in {where}")
    if dist <= 0:
        raise InputError(f"camera_distance_m in {where} must be positive")
    for vid, rec in timing["vehicles"].items():
        if not isinstance(rec, dict):
            raise InputError(f"entry {vid!r} in {where} must be an object")
    return dist, timing["vehicles"]


def load_truth(root: Path, template_ids: list[str], candidate_ids: set[str]) -> dict[str, str | None]:
    """Ground truth {cam2 id: cam1 id or None}: DIR/truth.json if present, else equal ids."""
    p = root / "truth.json"
    if p.is_file():
        try:
            raw = json.loads(p.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise InputError(f"{p} is not valid JSON") from None
        if not isinstance(raw, dict):
            raise InputError(f"{p} must map cam2 ids to cam1 ids")
        return {t: (raw.get(t) if raw.get(t) in candidate_ids else None) for t in template_ids}
    return {t: (t if t in candidate_ids else None) for t in template_ids}


def read_crop(path: Path) -> np.ndarray:
    """A crop file as grey float32 (H, W) in [0, 1]."""
    return to_grey(read_image(path, "nir", min_side=MIN_CROP_SIDE))


def signatures_of(vehicles: list[Vehicle], length: int = 150, interpolation: str = "nearest") -> np.ndarray:
    """(n, 4, length) signatures; computed from the crop files unless already given."""
    out = np.zeros((len(vehicles), 4, length), np.float32)
    for i, v in enumerate(vehicles):
        if v.signature is None:
            if v.path is None:
                raise InputError(f"vehicle {v.id!r} has neither a signature nor an image")
            v.signature = compute_signatures(read_crop(v.path), length, interpolation)
        sig = np.asarray(v.signature, np.float32)
        if sig.shape[1:] != (length,) or sig.shape[0] not in (2, 4):
            raise InputError(f"vehicle {v.id!r} has a signature of the wrong length")
        out[i, : sig.shape[0]] = sig
    return out


def match_handover(
    templates: list[Vehicle], candidates: list[Vehicle], gate: Gate, directions: int = 4, length: int = 150
) -> dict:
    """Gate, score (signatures, Euclidean norm of the per-direction correlations) and assign.

    Returns the contract's ``{"assignments": [{"template", "candidate", "score"}], "unmatched": [ids]}``,
    templates in the order they entered cam2.
    """
    directions_for(directions)
    # Time order keeps each block of templates' gated candidates close together (fewer scored).
    templates = sorted(templates, key=lambda v: v.time)
    candidates = sorted(candidates, key=lambda v: v.time)
    T = signatures_of(templates, length)
    C = signatures_of(candidates, length)
    feasible = gate.mask([t.time for t in templates], [t.speed_kmh for t in templates], [c.time for c in candidates])
    ps = match_vehicles(T, C, directions, pairs=feasible)  # only gated pairs are scored
    res = assign(ps.score, feasible & ~ps.different)
    return {
        "assignments": [
            {"template": templates[r].id, "candidate": candidates[c].id, "score": round(s, 6)} for r, c, s in res.pairs
        ],
        "unmatched": [templates[r].id for r in res.unmatched],
    }


def handover_dir(
    root,
    directions: int = 4,
    camera_distance_m: float | None = None,
    v_min_kmh: float = 40.0,
    v_max_kmh: float = 130.0,
    speed_tolerance: float = 0.3,
) -> dict:
    """``vmatch handover DIR``: load the folder and match; the camera distance defaults to the
    one in timing.json."""
    hs = load_handover_dir(root)
    gate = Gate(
        hs.camera_distance_m if camera_distance_m is None else camera_distance_m, v_min_kmh, v_max_kmh, speed_tolerance
    )
    return match_handover(hs.templates, hs.candidates, gate, directions)
