"""The fit of one image: time per stage and accuracy on synthetic 640x480 images.

    .venv/bin/python -m bench.bench_fit [--n 100] [--size 640x480] [--seed 0] [--no-locate]

For ``n`` random cases (``engine.sim.pose_cases.random_case``: one of the five templates over
clutter, noise, random SH light, full azimuth circle, elevation 5-35 deg, 35-80 % of the
width, off-centre) it runs the whole fit (``fit_image``: pose search, albedo, lighting)
with the true bbox and (unless --no-locate) ``recover_pose`` without any bbox, and prints the median milliseconds
of each stage - edges of the work frame, model selection (coarse library search of all
templates + quick searches), pose refinement and the template/flip choice, the whole pose
part, albedo, lighting, the whole fit - next to the 1000 ms target of the whole fit, then
the accuracy: correct template, azimuth / elevation errors. The first call (viewpoint
libraries, built or read from the disk cache) is timed apart.
"""

from __future__ import annotations

import sys
import time

import numpy as np

from bench.common import parser, run
from engine.matching.fit import fit_image
from engine.pose import make_work_frame, recover_pose
from engine.pose.locate import locate_vehicle
from engine.sim.pose_cases import angle_error_deg, random_case
from engine.templates.registry import list_templates

TARGET_MS = 1000.0


def _progress(it, total):
    if sys.stderr.isatty():
        from tqdm import tqdm

        return tqdm(it, total=total, file=sys.stderr)
    return it


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--n", type=int, default=100)
    ap.add_argument("--size", default="640x480")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-locate", action="store_true", help="skip the runs without a bbox")
    a = ap.parse_args()
    W, H = (int(v) for v in a.size.lower().split("x"))
    templates = list_templates()
    rng = np.random.default_rng(a.seed)
    cases = [random_case(rng, templates, W, H) for _ in range(a.n)]

    t = time.perf_counter()
    recover_pose(cases[0].image, cases[0].K, bbox=cases[0].bbox, templates=templates)
    first_ms = (time.perf_counter() - t) * 1000

    rows = {
        k: []
        for k in (
            "edges",
            "model_selection",
            "pose",
            "total_bbox",
            "albedo",
            "lighting",
            "whole_fit",
            "locate",
            "total_no_bbox",
        )
    }
    acc = {"bbox": [], "no_bbox": []}
    for c in _progress(cases, len(cases)):
        t = time.perf_counter()
        make_work_frame(c.image, c.K, c.bbox)
        rows["edges"].append((time.perf_counter() - t) * 1000)
        t = time.perf_counter()
        fit = fit_image(c.image, "visible", bbox=c.bbox, intrinsics=c.K)
        rows["whole_fit"].append((time.perf_counter() - t) * 1000)
        for k in ("model_selection", "pose", "albedo", "lighting"):
            rows[k].append(fit.timings_ms[k])
        rows["total_bbox"].append(fit.timings_ms["model_selection"] + fit.timings_ms["pose"])
        acc["bbox"].append(_errors(fit, c))
        if not a.no_locate:
            t = time.perf_counter()
            locate_vehicle(c.image, templates, max_candidates=3)
            rows["locate"].append((time.perf_counter() - t) * 1000)
            t = time.perf_counter()
            try:
                est = recover_pose(c.image, c.K, templates=templates)
                acc["no_bbox"].append(_errors(est, c))
            except Exception:  # NoVehicleFound counts as a miss
                acc["no_bbox"].append((False, 180.0, 90.0))
            rows["total_no_bbox"].append((time.perf_counter() - t) * 1000)

    print(
        f"the fit of one image, {W}x{H}, {a.n} synthetic images, 5 templates "
        f"(first call incl. viewpoint libraries: {first_ms:.0f} ms)"
    )
    print(f"{'stage':34s} {'median ms':>10s} {'p90 ms':>8s} {'/ 1 s target':>13s}")
    labels = {
        "edges": "edges (work frame, 2 levels)",
        "model_selection": "model selection (5 templates)",
        "pose": "pose refinement (3 templates)",
        "total_bbox": "whole pose part, bbox given",
        "albedo": "albedo (uniform + texel map)",
        "lighting": "lighting (9 SH / channel)",
        "whole_fit": "whole fit (fit_image), bbox given",
        "locate": "locate (no bbox)",
        "total_no_bbox": "whole pose part, no bbox",
    }
    for k, v in rows.items():
        if v:
            print(f"{labels[k]:34s} {np.median(v):10.0f} {np.percentile(v, 90):8.0f} {np.median(v) / TARGET_MS:13.2f}")
    print()
    print(f"{'accuracy':12s} {'template':>9s} {'med az':>7s} {'az<=15':>7s} {'az<=5':>6s} {'med el':>7s}")
    for k, v in acc.items():
        if not v:
            continue
        ok = np.array([x[0] for x in v])
        az = np.array([x[1] for x in v])
        el = np.array([x[2] for x in v])
        print(
            f"{k:12s} {ok.mean():9.0%} {np.median(az):7.1f} {np.mean(az <= 15):7.0%} {np.mean(az <= 5):6.0%} "
            f"{np.median(el):7.1f}"
        )


def _errors(est, c):
    return (
        est.model == c.template.id,
        angle_error_deg(est.pose.azimuth_deg, c.pose.azimuth_deg),
        abs(est.pose.elevation_deg - c.pose.elevation_deg),
    )


if __name__ == "__main__":
    run(main)
