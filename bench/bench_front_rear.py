"""Front or rear (engine.pose.front_rear): the winner against its turned-round twin.

    .venv/bin/python -m bench.bench_front_rear [--sets apollo,cycles,rear,kitti] [--modes box,jitter,small]
                                               [--fit-set cycles] [--rows OUT.pkl] [--load OUT.pkl]

Modes: ``box`` (the manifest's), ``jitter`` (bench_real_fit's five boxes), ``small`` (the
image shrunk so the box is 30-80 px long, as KITTI's cars: ``shrunk``). Per fit (the pose
search as ``engine.matching.fit.fit_image`` runs it: integer box, one BLAS thread) the winner
and the twin (``details["twin"]``), their choice costs and azimuth errors, and the end
features of both (``end_features``). Printed:

* per feature, where the twin's minus the winner's differs by more than 0.02 and one of the
  two is within 30 deg while the other is over 90 off: how often its sign agrees with the
  truth (positive = the winner is right), per set;
* the logistic ``p = 1 / (1 + exp(-(A + B ln ratio [+ W f])))`` fitted on ``--fit-set``
  (label: the winner's azimuth error under 90 deg) with the cost ratio alone, with the
  decision's lamp cue (``lamp_ends``) and with each feature, judged on the other sets: log
  loss, the calibration table (stated p against the share right), and what turning the
  winner round at p < 0.5 would do (within 20 deg, turned round 150-210 deg, others).

``--rows`` keeps the fits (a pickle) and ``--load`` reads them back instead of fitting.
"""

from __future__ import annotations

import argparse
import math
import pickle
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.bench_real_fit import DATA, JITTER_BOXES, jittered, kitti_cases, manifest_cases, rear_cases  # noqa: E402
from engine.core.blas import single_thread_blas  # noqa: E402
from engine.core.camera import Intrinsics  # noqa: E402
from engine.core.errors import VmatchError  # noqa: E402
from engine.core.imageio import read_image  # noqa: E402
from engine.matching.work_view import parse_bbox  # noqa: E402
from engine.pose.front_rear import FEATURES, end_features, lamp_ends  # noqa: E402
from engine.pose.search import PoseSearchSettings, recover_pose  # noqa: E402
from engine.sim.pose_cases import angle_error_deg  # noqa: E402

BINS = (0.0, 0.5, 0.7, 0.9, 0.97, 1.0)
SMALL_PX = (30.0, 80.0)  # ``small`` mode: the image shrunk so the box's long side is this many px (seeded)


def shrunk(img: np.ndarray, K: Intrinsics, box, long_px: float):
    """The image scaled (area-averaged) so ``box``'s long side is ``long_px``, with its
    intrinsics and box: a vehicle as small as KITTI's. Worked number: a 400 px box and 50 px
    scale a 640 x 480 image to 80 x 60 (pixel centres kept, as ``Intrinsics.scaled``)."""
    import cv2

    s = long_px / max(box[2], box[3])
    H, W = img.shape[:2]
    w2, h2 = max(32, round(W * s)), max(32, round(H * s))
    sx, sy = w2 / W, h2 / H
    small = cv2.resize(np.ascontiguousarray(img), (w2, h2), interpolation=cv2.INTER_AREA)
    K2 = Intrinsics(K.fx * sx, K.fy * sy, (K.cx + 0.5) * sx - 0.5, (K.cy + 0.5) * sy - 0.5, w2, h2)
    x, y, w, h = box
    return small, K2, [(x + 0.5) * sx - 0.5, (y + 0.5) * sy - 0.5, w * sx, h * sy]


def fit_rows(sets, modes, seed: int = 0) -> list[dict]:
    loaders = {
        "apollo": lambda: manifest_cases(DATA / "apollo-dev" / "pose", None),
        "cycles": lambda: manifest_cases(DATA / "cycles-dev" / "galleries", None),
        "rear": rear_cases,
        "kitti": kitti_cases,
    }
    rows = []
    for name in sets:
        cases = loaders[name]()
        for mode in modes:
            if mode in ("jitter", "small") and name in ("rear", "kitti"):
                continue
            rng = np.random.default_rng(seed)
            for c in cases:
                img = read_image(c["path"])
                H, W = img.shape[:2]
                K = Intrinsics.default(W, H) if c["K"] is None else Intrinsics(*c["K"], W, H)
                if mode == "small":
                    img, K, box = shrunk(img, K, c["bbox"], rng.uniform(*SMALL_PX))
                    rows.append(_one(name, mode, c, img, K, parse_bbox(box, img.shape[1], img.shape[0])))
                    continue
                boxes = [c["bbox"]] if mode == "box" else [jittered(c["bbox"], rng, W, H) for _ in range(JITTER_BOXES)]
                for b in boxes:
                    rows.append(_one(name, mode, c, img, K, parse_bbox(b, W, H)))
    return rows


def _one(name, mode, c, img, K, box) -> dict:
    try:
        with single_thread_blas():
            est = recover_pose(img, K, bbox=box, settings=PoseSearchSettings(turn_round=False))
    except VmatchError as exc:
        return {"set": name, "mode": mode, "name": c["name"], "error": str(exc)}
    tw = est.details.get("twin")
    win_t = est.template
    r = {
        "set": name,
        "mode": mode,
        "name": c["name"],
        "costs": (est.details["choice_cost"], math.inf if tw is None else tw["cost"]),
        "p": est.details["front_rear"]["p"],
        "err_win": angle_error_deg(est.pose.azimuth_deg, c["az"]),
        "err_twin": None if tw is None else angle_error_deg(tw["pose"].azimuth_deg, c["az"]),
        "f_win": end_features(img, win_t, est.pose, K),
        "poses": (est.model, est.pose.to_dict(), None if tw is None else (tw["model"], tw["pose"].to_dict())),
    }
    if tw is not None:
        from engine.templates.registry import get_template

        r["f_twin"] = end_features(img, get_template(tw["model"]), tw["pose"], K)
    return r


def features(r: dict, names) -> np.ndarray:
    c1, c2 = r["costs"]
    ratio = c2 / c1 if math.isfinite(c2) else 3.0
    x = [1.0, math.log(min(max(ratio, 1 / 3), 3))]
    ft = r.get("f_twin", r["f_win"])
    return np.array(x + [lamp_ends(r["f_win"], ft) if k == "lamp_ends" else ft[k] - r["f_win"][k] for k in names])


def logistic(X: np.ndarray, y: np.ndarray, l2: float = 0.1) -> np.ndarray:
    """Maximum likelihood (Newton, a small ridge) of a logistic in the columns of X."""
    w = np.zeros(X.shape[1])
    for _ in range(100):
        p = 1 / (1 + np.exp(-X @ w))
        g = X.T @ (p - y) + l2 * w
        w -= np.linalg.solve((X.T * (p * (1 - p))) @ X + l2 * np.eye(len(w)), g)
    return w


def outcome(errs) -> str:
    e = np.asarray(errs)
    return f"within 20 {np.sum(e <= 20):3d}  turned {np.sum(e >= 150):3d}  others {np.sum((e > 20) & (e < 150)):3d}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sets", default="apollo,cycles,rear,kitti")
    ap.add_argument("--modes", default="box,jitter")
    ap.add_argument("--fit-set", default="cycles")
    ap.add_argument("--rows", type=Path, default=None)
    ap.add_argument("--load", type=Path, default=None)
    a = ap.parse_args()
    rows = pickle.loads(a.load.read_bytes()) if a.load else fit_rows(a.sets.split(","), a.modes.split(","))
    if a.rows:
        a.rows.write_bytes(pickle.dumps(rows))
    rows = [r for r in rows if "error" not in r]
    groups = {s: [r for r in rows if r["set"] == s] for s in dict.fromkeys(r["set"] for r in rows)}
    print("sign agreement (twin minus winner > 0 <=> the winner is right), |d| > 0.02:")
    for s, rr in groups.items():
        pairs = [
            r
            for r in rr
            if r["err_twin"] is not None
            and min(r["err_win"], r["err_twin"]) < 30
            and max(r["err_win"], r["err_twin"]) > 90
        ]
        X = np.array([features(r, FEATURES + ("lamp_ends",))[1:] for r in pairs]).reshape(len(pairs), -1)
        y = np.array([r["err_win"] < r["err_twin"] for r in pairs])
        cells = []
        for j, k in enumerate(("cost",) + FEATURES + ("lamp_ends",)):
            m = np.abs(X[:, j]) > 0.02 if len(pairs) else np.zeros(0, bool)
            cells.append(f"{k} {((X[m, j] > 0) == y[m]).mean():.2f}/{m.sum()}" if m.sum() else f"{k} -")
        print(f"  {s:7s} pairs {len(pairs):3d}: " + "  ".join(cells))
    train = groups.get(a.fit_set, [])
    for extra in [(), ("lamp_ends",)] + [(k,) for k in FEATURES]:
        X = np.array([features(r, extra) for r in train])
        y = np.array([r["err_win"] < 90 for r in train], float)
        w = logistic(X, y)
        print(
            f"p on cost ratio{' + ' + extra[0] if extra else ''}: w = {np.round(w, 3).tolist()} (fitted on {a.fit_set})"
        )
        for s, rr in groups.items():
            if s == a.fit_set:
                continue
            p = np.array([1 / (1 + np.exp(-features(r, extra) @ w)) for r in rr])
            ok = np.array([r["err_win"] < 90 for r in rr])
            ll = float(-np.mean(np.where(ok, np.log(p), np.log(1 - p))))
            turned = [r["err_twin"] if q < 0.5 and r["err_twin"] is not None else r["err_win"] for q, r in zip(p, rr)]
            print(f"  {s:7s} n {len(rr):3d}  log loss {ll:.3f}  winner: {outcome([r['err_win'] for r in rr])}")
            print(f"  {'':7s}        turned round at p < 0.5: {outcome(turned)}")
            if not extra or extra == ("lamp_ends",):
                for lo, hi in zip(BINS[:-1], BINS[1:]):
                    m = (p >= lo) & ((p < hi) | (hi == 1.0))
                    if m.sum():
                        print(
                            f"      p [{lo:.2f}, {hi:.2f}]  n {m.sum():3d}"
                            f"  stated {p[m].mean():.3f}  right {ok[m].mean():.3f}"
                        )


if __name__ == "__main__":
    main()
