"""Front or rear (engine.pose.front_rear): the winner against its turned-round twin.

    .venv/bin/python -m bench.bench_front_rear [--sets apollo,cycles,galleries,rear,kitti]
        [--modes box,jitter,small] [--fit-set cycles] [--grille-set galleries]
        [--rows OUT.pkl] [--load OUT.pkl [--refeature]]

Sets: bench_real_fit's, and ``galleries`` (apollo-dev/galleries: 50 renders of 10 CAD cars,
none of them a mesh of apollo-dev/pose). Modes: ``box`` (the manifest's), ``jitter``
(bench_real_fit's five boxes), ``small`` (the image shrunk so the box is 30-80 px long, as
KITTI's cars: ``shrunk``). Per fit (the pose search as ``engine.matching.fit.fit_image`` runs
it: integer box, one BLAS thread, never turned round) the winner and the twin
(``details["twin"]``), their choice costs and azimuth errors, and the end features of both
(``end_features``). Printed:

* per feature and cue, where the twin's minus the winner's differs by more than 0.02 and one
  of the two is within 30 deg while the other is over 90 off: how often its sign agrees with
  the truth (positive = the winner is right), per set;
* the logistic ``p = 1 / (1 + exp(-(A + B ln ratio [+ W f])))`` fitted on ``--fit-set``
  (label: the winner's azimuth error under 90 deg) with the cost ratio alone, with the
  decision's lamp cue (``lamp_ends``) and with each feature, judged on the other sets: log
  loss, the calibration table (stated p against the share right), and what turning the
  winner round at p < 0.5 would do (within 20 deg, turned round 150-210 deg, others);
* the grille cue (``grille_shares``, ``grille_ends``; measured here, not in the decision): its
  weight D, band share and smallest vehicle fitted on ``--grille-set`` beside the
  cost-and-lamp logistic of ``--fit-set`` (held fixed; ``--bands``: the band's height too),
  every set judged with both (calibration: the stated p of the answer given against the
  share of answers not turned round); then the same with the decision as shipped
  (``decide``).

What the grille cue did (main e448184, ``--sets apollo,cycles,galleries,rear,kitti --modes
box,jitter,small --bands``; within 20 deg / turned round / others). Its sign agreed with the
truth in 0.82 of 202 apollo-dev/pose pairs and 0.77 of 229 apollo-dev/galleries pairs, but
0.57 of 152 on the cycles-dev toys and 1 of 3 vehicle-rear, 0 of 2 KITTI pairs: on real
rears the band falls on black bumpers and the shadow under the vehicle (KITTI 000001's dark
truck, 000002's dark car). Fitted on apollo-dev/galleries (D 3.34, share 0.05, no size
guard; fitted on cycles-dev it takes the wrong sign, D -0.85 at share 0.25) beside the
cycles-dev logistic [0.15, 4.056, 6.199], against the decision as shipped: apollo-dev/pose
boxes 39/0/1 -> 39/0/1, jittered 185/9/6 -> 186/7/7 (q14's dark-grilled pickup and one q28
box turned right, one q09 box wrong), shrunk 38/2/0 -> 39/1/0; vehicle-rear 5/0/1 -> 5/0/1;
KITTI 2/0/1 -> 1/1/1 (the truck turned to a front, at z = -0.05: fitted on galleries' boxes
and jitter alone, D 3.24, it stays 2/0/1); cycles-dev boxes 23/8/9 -> 25/5/10, jittered
108/44/48 -> 105/45/50, shrunk 23/7/10 -> 22/6/12. Its band's height fitted on galleries as
well, (0.4, 0.55) of the height (log loss 0.147, against 0.159), judged worse:
apollo-dev/pose boxes 38/1/1, jittered 182/11/7, KITTI 1/1/1. A gain of one fit in 200 that
a better fit of its own parameters takes back, and the wrong sign on real rears: not in
``decide``.

The red-paint lamp cue (``engine.pose.front_rear``: on paint whose upper-quartile redness is
above RED_BODY only ``lit`` lamp-red pixels count, as bright as the vehicle's median value and
more saturated than its upper quartile; weight C_RED, printed last as fitted on ``--fit-set``
with A, B, C held). On the stored poses of main 6fa43e4 (``--load ... --refeature``; within
20 / turned round / others), the cue as it was (off on red paint) -> the lamp share ungated
(front-rear-2's lead, weight 2.21 refitted on cycles-dev here) -> gated ``lit`` (1.95):
apollo-dev/pose boxes 39/0/1 -> 38/1/1 (q22, the maroon SUV's front: its lamp-red pixels
are shadows at value 0.16 against the median 0.27) -> 39/0/1; jittered 185/9/6 -> 186/8/6
(q22 x5 wrong, q23 / q38 x6 right; front-rear-2 had 187/7/6 at 2.23) -> 191/3/6;
apollo-dev/galleries boxes 49/0/1 and jittered 244/2/4 throughout; vehicle-rear 5/0/1 and
KITTI 2/0/1 (no red paint) throughout; cycles-dev (fitted on) boxes 23/8/9 -> 24/7/9 ->
24/7/9, jittered 108/44/48 -> 112/39/49 -> 111/40/49. Saturation alone does not tell the
shadows: q22's are more saturated (median 0.67) than its paint's upper quartile (0.45);
brightness does. The same gates against the paint's own pixels (redness above RED_BODY)
instead of the whole vehicle's: 31/4/0 of apollo's 35 red jittered fits (weight 0.73),
against 34/1/0.

``--rows`` keeps the fits (a pickle) and ``--load`` reads them back instead of fitting;
``--refeature`` recomputes the end features of loaded box and jitter rows at their poses.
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

from bench.bench_real_fit import JITTER_BOXES, jittered, set_loaders  # noqa: E402
from bench.front_rear_grille import (  # noqa: E402
    BANDS,
    GRILLE_Z,
    MIN_PXS,
    SHARES,
    SIGN_SHARE,
    grille_column,
    grille_ends,
    grille_shares,
)
from engine.core.blas import single_thread_blas  # noqa: E402
from engine.core.camera import Intrinsics  # noqa: E402
from engine.core.errors import VmatchError  # noqa: E402
from engine.core.imageio import read_image  # noqa: E402
from engine.matching.work_view import parse_bbox  # noqa: E402
from engine.pose.appearance import RED_BODY  # noqa: E402
from engine.pose.front_rear import C_RED, FEATURES, C, decide, end_features, lamp_ends, twin_z  # noqa: E402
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


LOADERS = set_loaders()


def fit_rows(sets, modes, seed: int = 0) -> list[dict]:
    rows = []
    for name in sets:
        cases = LOADERS[name]()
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
        "g_win": grille_shares(img, win_t, est.pose, K),
        "g_twin": None,
        "poses": (est.model, est.pose.to_dict(), None if tw is None else (tw["model"], tw["pose"].to_dict())),
    }
    if tw is not None:
        from engine.templates.registry import get_template

        r["f_twin"] = end_features(img, get_template(tw["model"]), tw["pose"], K)
        r["g_twin"] = grille_shares(img, get_template(tw["model"]), tw["pose"], K)
    return r


def refeature(rows: list[dict], band=GRILLE_Z, grille_only: bool = False) -> None:
    """The end features (``end_features``, ``grille_shares`` with ``band``) of every ``box`` /
    ``jitter`` row recomputed at its stored poses (the fits are the same; a new cue needs no
    refit)."""
    from engine.core.camera import Pose
    from engine.templates.registry import get_template

    cases = {(s, c["name"]): c for s in {r["set"] for r in rows} for c in LOADERS[s]()}
    for r in rows:
        if "error" in r or r["mode"] not in ("box", "jitter"):
            continue
        c = cases[(r["set"], r["name"])]
        img = read_image(c["path"])
        H, W = img.shape[:2]
        K = Intrinsics.default(W, H) if c["K"] is None else Intrinsics(*c["K"], W, H)
        model, pose, tw = r["poses"]
        for key, (m, d) in (("win", (model, pose)), ("twin", tw)) if tw is not None else (("win", (model, pose)),):
            tpl, ps = get_template(m), Pose.from_dict(d)
            r["g_" + key] = grille_shares(img, tpl, ps, K, band)
            if not grille_only:
                r["f_" + key] = end_features(img, tpl, ps, K)


def fit_grille(rr: list[dict], w: np.ndarray, verbose: bool = True) -> tuple[float, float, float, float]:
    """(D, share, min px): the grille cue's weight, band share and smallest vehicle by maximum
    likelihood on ``rr`` with the cost-and-lamp logistic ``w`` as a fixed offset (share and
    size over SHARES x MIN_PXS, D by Newton) and its log loss."""
    y = np.array([r["err_win"] < 90 for r in rr], float)
    off = np.array([features(r, ("lamp_ends",)) for r in rr]) @ w
    best = None
    for share, min_px in [(s, v) for s in SHARES for v in MIN_PXS]:
        g = grille_column(rr, share, min_px)
        d = offset_weight(off, g, y, iters=50)
        p = 1 / (1 + np.exp(-(off + d * g)))
        ll = float(-np.mean(np.where(y > 0, np.log(p), np.log(1 - p))))
        if verbose:
            print(f"  share {share:.2f} min px {min_px:5.0f}: D {d:6.2f}  log loss {ll:.4f}")
        if best is None or ll < best[0] - 1e-6:
            best = (ll, d, share, min_px)
    return best[1], best[2], best[3], best[0]


def fit_bands(rows: list[dict], w: np.ndarray, grille_set: str) -> None:
    """The grille band's height over BANDS: each band's best fit (``fit_grille``) on the box
    and jitter rows of ``grille_set``, their grille shares recomputed."""
    import copy

    rr = [copy.deepcopy(r) for r in rows if r["set"] == grille_set and r["mode"] in ("box", "jitter")]
    print(f"grille band's height fitted on {grille_set} (box and jitter):")
    for band in BANDS:
        refeature(rr, band, grille_only=True)
        d, share, min_px, ll = fit_grille(rr, w, verbose=False)
        print(f"  band {band}: D {d:.2f} share {share:.2f} min px {min_px:.0f}  log loss {ll:.4f}")


def judge(groups: dict, prob) -> None:
    """Per set and mode: the winner as the search left it, and after turning it round at
    ``prob(r) < 0.5``; the calibration of the probability of the answer given."""
    for s, rr in groups.items():
        for mode in dict.fromkeys(r["mode"] for r in rr):
            m_rr = [r for r in rr if r["mode"] == mode]
            p = np.array([prob(r) for r in m_rr])
            turned = [r["err_twin"] if q < 0.5 and r["err_twin"] is not None else r["err_win"] for q, r in zip(p, m_rr)]
            print(f"  {s + '/' + mode:17s} winner {outcome([r['err_win'] for r in m_rr])}")
            print(f"  {'':17s} decided {outcome(turned)}")
        p = np.array([prob(r) for r in rr])
        flip = np.array([q < 0.5 and r["err_twin"] is not None for q, r in zip(p, rr)])
        stated = np.where(flip, 1 - p, p)
        ok = np.array([(r["err_twin"] if f else r["err_win"]) < 90 for f, r in zip(flip, rr)])
        for lo, hi in zip(BINS[:-1], BINS[1:]):
            m = (stated >= lo) & ((stated < hi) | (hi == 1.0))
            if m.sum():
                print(f"      p [{lo:.2f}, {hi:.2f}]  n {m.sum():3d}  stated {stated[m].mean():.3f}", end="")
                print(f"  right {ok[m].mean():.3f}")


def features(r: dict, names) -> np.ndarray:
    c1, c2 = r["costs"]
    ratio = c2 / c1 if math.isfinite(c2) else 3.0
    x = [1.0, math.log(min(max(ratio, 1 / 3), 3))]
    ft = r.get("f_twin", r["f_win"])
    cues = {
        "lamp_ends": lambda: lamp_ends(r["f_win"], ft),
        "grille_ends": lambda: grille_ends(r["g_win"], r.get("g_twin"), SIGN_SHARE),
    }
    return np.array(x + [cues[k]() if k in cues else ft[k] - r["f_win"][k] for k in names])


def logistic(X: np.ndarray, y: np.ndarray, l2: float = 0.1) -> np.ndarray:
    """Maximum likelihood (Newton, a small ridge) of a logistic in the columns of X."""
    w = np.zeros(X.shape[1])
    for _ in range(100):
        p = 1 / (1 + np.exp(-X @ w))
        g = X.T @ (p - y) + l2 * w
        w -= np.linalg.solve((X.T * (p * (1 - p))) @ X + l2 * np.eye(len(w)), g)
    return w


def fit_red_weight(rr: list[dict]) -> float:
    """C_RED by maximum likelihood (Newton, a small ridge) on the red-paint rows of ``rr``
    (upper-quartile redness above RED_BODY at either pose), the decision's A, B, C held: the
    red cue ``lamp_ends`` / (C_RED / C) beside the offset ``twin_z`` without it."""
    red = [r for r in rr if "f_twin" in r and max(r["f_win"]["paint"], r["f_twin"]["paint"]) > RED_BODY]
    if not red:
        return 0.0
    off = np.array([twin_z(*r["costs"]) for r in red])
    x = np.array([lamp_ends(r["f_win"], r["f_twin"]) * C / C_RED for r in red])
    y = np.array([r["err_win"] < 90 for r in red], float)
    return offset_weight(off, x, y, iters=60)


def offset_weight(off: np.ndarray, x: np.ndarray, y: np.ndarray, iters: int, ridge: float = 0.1) -> float:
    """The weight d of one cue ``x`` beside a fixed log-odds offset ``off`` by maximum likelihood
    (``p = sigmoid(off + d x)``, Newton steps, a ``ridge`` on d) for labels ``y``."""
    d = 0.0
    for _ in range(iters):
        p = 1 / (1 + np.exp(-(off + d * x)))
        d -= (x @ (p - y) + ridge * d) / (x @ (x * p * (1 - p)) + ridge)
    return float(d)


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
    ap.add_argument("--grille-set", default="galleries", help="the set the grille cue's weight and share are fitted on")
    ap.add_argument("--refeature", action="store_true", help="recompute the end features of loaded rows")
    ap.add_argument("--bands", action="store_true", help="fit the grille band's height too (BANDS)")
    a = ap.parse_args()
    rows = pickle.loads(a.load.read_bytes()) if a.load else fit_rows(a.sets.split(","), a.modes.split(","))
    if a.refeature:
        refeature(rows)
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
        X = np.array([features(r, FEATURES + ("lamp_ends", "grille_ends"))[1:] for r in pairs]).reshape(len(pairs), -1)
        y = np.array([r["err_win"] < r["err_twin"] for r in pairs])
        cells = []
        for j, k in enumerate(("cost",) + FEATURES + ("lamp_ends", "grille_ends")):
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

    X = np.array([features(r, ("lamp_ends",)) for r in train])
    w = logistic(X, np.array([r["err_win"] < 90 for r in train], float))
    if groups.get(a.grille_set) and all("g_win" in r for r in groups[a.grille_set]):
        print(f"grille cue fitted on {a.grille_set} beside the cost-and-lamp logistic {np.round(w, 3).tolist()}:")
        if a.bands:
            fit_bands(rows, w, a.grille_set)
        d, share, min_px, _ = fit_grille(groups[a.grille_set], w)
        print(
            f"  -> D {d:.3f}, share {share:.2f}, min px {min_px:.0f}; judged (every set but {a.fit_set}"
            f" and {a.grille_set} is held out), the cost-and-lamp logistic of {a.fit_set} plus the grille cue:"
        )
        judge(
            groups,
            lambda r: 1 / (1 + np.exp(-(features(r, ("lamp_ends",)) @ w + d * grille_column([r], share, min_px)[0]))),
        )
    c_red = fit_red_weight(train)
    print(f"red paint's lamp weight (lit lamps, A, B, C held) fitted on {a.fit_set}: {c_red:.3f} (shipped {C_RED})")
    print("the decision as shipped (engine.pose.front_rear.decide, no grille cue):")
    judge(groups, lambda r: decide(*r["costs"], lamp_ends(r["f_win"], r.get("f_twin", r["f_win"]))))


if __name__ == "__main__":
    main()
