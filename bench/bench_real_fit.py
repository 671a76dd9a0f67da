"""The fit on vehicles that are not ours: pose, class, box jitter, no box, time per stage.

    .venv/bin/python bench/bench_real_fit.py [--sets apollo,cycles,rear,kitti] [--modes box,jitter,nobox]
                                             [--n 40] [--seed 0] [--json OUT]

Sets (read in place from ../shared/data, never copied):

* ``apollo``: apollo-dev/pose, 40 Cycles renders of real CAD cars (ApolloCar3D), azimuth
  stratified over the circle; the manifest's box and intrinsics; class = the manifest's
  ``vehicles[].category`` (sedan, suv, compact).
* ``cycles``: cycles-dev/galleries, 40 Cycles renders of 8 Kenney toy vehicles; same fields.
* ``galleries``: apollo-dev/galleries, 50 Cycles renders of 10 other ApolloCar3D cars (none a
  mesh of apollo-dev/pose; the recognition galleries); same fields.
* ``rear``: vehicle-rear, six real rear-view frames of one white VW Gol (truth: azimuth 180);
  the box is the visible car as a user draws it (``engine.evaluation.vehicle_rear``, by eye:
  the camera's crops cut the roof off at the top and, for camera 2, the sides), so the fit
  has to treat a vehicle cut by the image border.
* ``kitti``: the three labelled vehicles of the two KITTI frames (truth from the 3D labels,
  ``tests/engine/pose/test_real_photos.py`` derives the convention).

Modes: ``box`` (the given box), ``jitter`` (five boxes per image: centre moved by up to 4 %
of the box, each side scaled by 0.93-1.08, seeded), ``nobox`` (the vehicle located by the
fit), ``fill`` (no box either, the image cropped to the box plus ``FILL_MARGIN`` on each side:
a vehicle filling the photo; manifest sets only). Printed per set and mode: median azimuth error, share
within 20 deg (and 30 deg for
``rear``), median elevation error, right class, median / p90 whole-fit time and the median
of each stage; for ``jitter`` also the median per-image spread (the largest angular
distance between an image's five azimuths). Errors are angular distances on the circle.
``--adapted-shape``: the fit also tries the leading templates stretched in height
(engine.templates.shape), its ``shape`` stage printed. ``--template-views``: each fit also gets its template views
(engine.matching.template_views), printed as
the ``views`` stage beside the fit's own time.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from engine.core.camera import Intrinsics  # noqa: E402
from engine.core.errors import VmatchError  # noqa: E402
from engine.core.imageio import read_image  # noqa: E402
from engine.evaluation.kitti import kitti_vehicles  # noqa: E402
from engine.evaluation.vehicle_rear import REAR_AZIMUTH_DEG, REAR_CATEGORY, rear_frames  # noqa: E402
from engine.matching.recipe import FitRecipe  # noqa: E402
from engine.sim.pose_cases import angle_error_deg  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
JITTER_SHIFT = 0.04
JITTER_SCALE = (0.93, 1.08)
JITTER_BOXES = 5
FILL_MARGIN = 0.04
TURNED_DEG = 150.0  # an azimuth this far off (or more) is the vehicle turned round
CALIBRATION_BINS = (
    0.0,
    0.5,
    0.7,
    0.9,
    0.97,
    1.0,
)  # ``fill`` mode: the crop around the box, fraction of its size on each side


def manifest_cases(root: Path, n: int | None) -> list[dict]:
    man = json.loads((root / "manifest.json").read_text())
    category = {v["vehicle_id"]: v["category"] for v in man["vehicles"]}
    out = []
    for rec in man["images"][:n]:
        k = rec["intrinsics"]
        out.append(
            {
                "name": rec["file"],
                "path": root / rec["file"],
                "bbox": rec["bbox"],
                "K": (k["fx"], k["fy"], k["cx"], k["cy"]),
                "az": rec["pose"]["azimuth_deg"],
                "el": rec["pose"]["elevation_deg"],
                "category": category[rec["vehicle_id"]],
            }
        )
    return out


def rear_cases() -> list[dict]:
    """The six frames with their drawn boxes (engine.evaluation.vehicle_rear)."""
    return [
        {
            "name": f.name,
            "path": f.image,
            "bbox": list(f.bbox),
            "K": None,
            "az": REAR_AZIMUTH_DEG,
            "el": None,
            "category": REAR_CATEGORY,
        }
        for f in rear_frames(DATA / "vehicle-rear")
    ]


def kitti_cases() -> list[dict]:
    kind_category = {"Car": "sedan", "Van": "suv", "Truck": "truck"}
    return [
        {
            "name": v.name,
            "path": v.image,
            "bbox": list(v.bbox),
            "K": v.K,
            "az": v.azimuth_deg,
            "el": v.elevation_deg,
            "category": kind_category[v.kind],
        }
        for v in kitti_vehicles(DATA / "kitti")
    ]


def set_loaders(n: int | None = None) -> dict:
    """Per set name (module docstring) a function giving its cases (the first ``n`` of a
    manifest set)."""
    return {
        "apollo": lambda: manifest_cases(DATA / "apollo-dev" / "pose", n),
        "cycles": lambda: manifest_cases(DATA / "cycles-dev" / "galleries", n),
        "galleries": lambda: manifest_cases(DATA / "apollo-dev" / "galleries", n),
        "rear": rear_cases,
        "kitti": kitti_cases,
    }


def jittered(box, rng, W: int, H: int) -> list[float]:
    """``box`` with its centre moved by up to JITTER_SHIFT of its size and each side scaled
    in JITTER_SCALE, clipped to the image."""
    x, y, w, h = box
    cx = x + w / 2 + rng.uniform(-JITTER_SHIFT, JITTER_SHIFT) * w
    cy = y + h / 2 + rng.uniform(-JITTER_SHIFT, JITTER_SHIFT) * h
    w2, h2 = w * rng.uniform(*JITTER_SCALE), h * rng.uniform(*JITTER_SCALE)
    x0, y0 = max(0.0, cx - w2 / 2), max(0.0, cy - h2 / 2)
    x1, y1 = min(float(W), cx + w2 / 2), min(float(H), cy + h2 / 2)
    return [x0, y0, x1 - x0, y1 - y0]


def fit_one(case: dict, img: np.ndarray, bbox, recipe: FitRecipe) -> dict:
    H, W = img.shape[:2]
    K = None if case["K"] is None else Intrinsics(*case["K"], W, H)
    t0 = time.perf_counter()
    try:
        fit = recipe.without_views().fit(img, "visible", bbox=bbox, intrinsics=K)
    except VmatchError as exc:
        return {"name": case["name"], "error": str(exc), "ms": 1e3 * (time.perf_counter() - t0)}
    fit_ms = 1e3 * (time.perf_counter() - t0)
    recipe.add_views(img, fit)  # what match, recognize and enrollment add (engine.matching.template_views)
    j = fit.to_json()
    out = {
        "name": case["name"],
        "model": j["model"],
        "category": j.get("category", j["model"]),
        "az": j["pose"]["azimuth_deg"],
        "el": j["pose"]["elevation_deg"],
        "az_err": angle_error_deg(j["pose"]["azimuth_deg"], case["az"]),
        "el_err": None if case["el"] is None else abs(j["pose"]["elevation_deg"] - case["el"]),
        "right_class": j.get("category", j["model"]) == case["category"],
        "height_scale": j["shape"]["params"]["height_scale"],
        "el_signed": None if case["el"] is None else j["pose"]["elevation_deg"] - case["el"],
        "confidence": j.get("confidence"),
        "front_rear": j.get("front_rear"),
        "ms": fit_ms,
        "choice_cost": fit.evidence.get("choice_cost"),
        "rival_cost": fit.evidence.get("rival_cost"),
        "stages": {k: float(v) for k, v in fit.timings_ms.items()},
    }
    return out


def filled(img: np.ndarray, case: dict) -> tuple[np.ndarray, dict]:
    """The image cropped to the case's box plus FILL_MARGIN, and the case with its intrinsics
    moved to the crop (the vehicle fills the photo)."""
    H, W = img.shape[:2]
    x, y, w, h = case["bbox"]
    x0, y0 = int(max(0, x - FILL_MARGIN * w)), int(max(0, y - FILL_MARGIN * h))
    x1, y1 = int(min(W, x + w + FILL_MARGIN * w)), int(min(H, y + h + FILL_MARGIN * h))
    fx, fy, cx, cy = case["K"]
    return img[y0:y1, x0:x1], {**case, "K": (fx, fy, cx - x0, cy - y0)}


def spread_deg(azimuths: list[float]) -> float:
    return max((angle_error_deg(a, b) for a in azimuths for b in azimuths), default=0.0)


def summary(rows: list[dict], truth_within=(20.0,)) -> dict:
    ok = [r for r in rows if "error" not in r]
    az = np.array([r["az_err"] for r in ok]) if ok else np.array([np.inf])
    el = [r["el_err"] for r in ok if r["el_err"] is not None]
    ms = np.array([r["ms"] for r in rows])
    stages: dict[str, list[float]] = {}
    for r in ok:
        for k, v in r["stages"].items():
            stages.setdefault(k, []).append(v)
    out = {
        "n": len(rows),
        "failed": len(rows) - len(ok),
        "median_az_err": float(np.median(az)),
        "median_el_err": float(np.median(el)) if el else None,
        "right_class": sum(r["right_class"] for r in ok),
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "stages_ms": {k: float(np.median(v)) for k, v in stages.items()},
    }
    for t in truth_within:
        out[f"within_{t:g}"] = int(np.sum(az <= t))
    # Turned round: 150-210 deg off (the front/rear flip); others: neither within 20 nor turned.
    out["turned"] = int(np.sum(az >= TURNED_DEG))
    out["others"] = int(np.sum((az > 20.0) & (az < TURNED_DEG)))
    return out


def calibration(rows: list[dict], edges=CALIBRATION_BINS) -> list[dict]:
    """The ``front_rear`` probability's calibration: per bin of stated p, the fits in it, their
    mean p and the share not turned round (azimuth error below 90 deg: the end seen is right)."""
    got = [
        (r["front_rear"]["p"], r["az_err"] < 90.0)
        for r in rows
        if r.get("front_rear") and r["front_rear"].get("p") is not None
    ]
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        b = [(p, ok) for p, ok in got if lo <= p < hi or (hi == edges[-1] and p == hi)]
        if b:
            out.append(
                {
                    "bin": [lo, hi],
                    "n": len(b),
                    "stated": float(np.mean([p for p, _ in b])),
                    "right": float(np.mean([ok for _, ok in b])),
                }
            )
    return out


def print_row(label: str, s: dict) -> None:
    within = "  ".join(f"<= {k[7:]} deg {s[k]:3d}/{s['n']}" for k in s if k.startswith("within_"))
    el = "  n/a" if s["median_el_err"] is None else f"{s['median_el_err']:5.1f}"
    extra = f"  spread {s['median_spread']:5.1f}" if "median_spread" in s else ""
    within += f"  turned {s['turned']:3d}  others {s['others']:3d}"
    print(
        f"{label:16s} az med {s['median_az_err']:6.1f}  {within}  el med {el}  class {s['right_class']:2d}/{s['n']}"
        f"  failed {s['failed']}  ms med {s['median_ms']:6.0f} p90 {s['p90_ms']:6.0f}{extra}"
    )
    print(" " * 16 + " stages (median ms): " + ", ".join(f"{k} {v:.0f}" for k, v in s["stages_ms"].items()))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="apollo,cycles,rear,kitti")
    ap.add_argument("--modes", default="box,jitter,nobox")
    ap.add_argument("--n", type=int, default=None, help="first N images of each manifest set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="write every row and summary here")
    ap.add_argument("-v", "--verbose", action="store_true", help="one line per fit")
    ap.add_argument(
        "--template-views",
        "--views",
        action="store_true",
        help="also make each fit's template views (as match, recognize and enrollment do); their "
        "time is the 'views' stage, the fit's time stays the fit alone",
    )
    ap.add_argument(
        "--adapted-shape",
        action="store_true",
        help="fit with the adapted shape (engine.templates.shape: stretched heights tried too)",
    )
    ap.add_argument("--adapt-shape", dest="adapted_shape", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args()
    recipe = FitRecipe(adapted_shape=a.adapted_shape, template_views=a.template_views)
    loaders = set_loaders(a.n)
    report: dict = {}
    print(f"{'set/mode':16s} (azimuth errors in deg; class = fitted category equals the truth's)")
    for name in a.sets.split(","):
        cases = loaders[name]()
        within = (20.0, 30.0) if name == "rear" else (20.0,)
        images = {p: read_image(p) for p in {c["path"] for c in cases}}  # KITTI frames hold several
        for mode in a.modes.split(","):
            if mode in ("jitter", "fill") and name in ("rear", "kitti"):
                continue
            rng = np.random.default_rng(a.seed)
            rows, spreads = [], []
            for c in cases:
                img = images[c["path"]]
                H, W = img.shape[:2]
                boxes = {
                    "box": [c["bbox"]],
                    "nobox": [None],
                    "fill": [None],
                    "jitter": [jittered(c["bbox"], rng, W, H) for _ in range(JITTER_BOXES)],
                }[mode]
                if mode == "fill":
                    crop, moved = filled(img, c)
                    got = [fit_one(moved, crop, None, recipe.without_views())]
                else:
                    got = [fit_one(c, img, b, recipe) for b in boxes]
                rows += got
                if mode == "jitter":
                    spreads.append(spread_deg([r["az"] for r in got if "az" in r]))
                if a.verbose:
                    for r in got:
                        print(
                            "   ",
                            json.dumps(
                                {k: (round(v, 1) if isinstance(v, float) else v) for k, v in r.items() if k != "stages"}
                            ),
                        )
            s = summary(rows, within)
            s["front_rear_calibration"] = calibration([r for r in rows if "error" not in r])
            if spreads:
                s["median_spread"] = float(np.median(spreads))
            print_row(f"{name}/{mode}", s)
            report[f"{name}/{mode}"] = {"summary": s, "rows": rows}
    every = [r for v in report.values() for r in v["rows"] if "error" not in r]
    print("front_rear p (every set and mode above): stated -> share not turned round")
    for b in calibration(every):
        print(
            f"  p in [{b['bin'][0]:.2f}, {b['bin'][1]:.2f}]  n {b['n']:4d}"
            f"  stated {b['stated']:.3f}  right {b['right']:.3f}"
        )
    if a.json:
        a.json.write_text(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()
