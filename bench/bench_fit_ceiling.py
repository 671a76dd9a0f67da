"""What the fit can reach on real cars: the ceilings behind #11's class and recognition targets.

    .venv/bin/python -m bench.bench_fit_ceiling [--data ../shared/data] [--skip-recognition]

Two tables on apollo-dev (ApolloCar3D CAD cars, Cycles renders; read in place, never copied):

1. **Class at the true pose** (apollo-dev/pose, 40 images, the manifest's box and intrinsics).
   Each car template (compact, sedan, suv, pickup) starts at the manifest's pose, its
   translation scaled by template length / car length (so it fills the car's place), and is
   refined by the paper's local search; the class is the template of the lowest choice cost
   (``engine.pose.choice``: robust edge distance x shading x camera priors), as the search
   decides it. Printed next to the search's own class, with the manifest categories'
   scale-free proportions (length / height, width / length): one image holds no absolute
   size (a pinhole image is unchanged when the scene is scaled about the camera centre),
   so a class is only as separable as these proportions and the shape details are.
2. **Recognition ceiling** (apollo-dev/galleries, 10 cars x 5 images, located without boxes):
   the full method's rank-1 at gallery size 1 with (a) the search's own fits; (b) the pose
   searched, the template forced to the car's category (a perfect class); (c) as (b) with
   that template stretched to the car's true length x width x height (a perfect class and
   a perfect overall shape: what an adapted shape could give at best); (d) the manifest's
   poses and the category's template (``evaluate recognition --known-poses``); (e) the
   manifest's poses and the stretched template (no pose error, the true overall shape).
   ApolloCar3D widths include the door mirrors: the body is taken MIRROR_M narrower.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from bench.common import parser, run, shared_data
from engine.core.camera import Intrinsics, Pose
from engine.core.imageio import read_image
from engine.core.mesh import Template
from engine.evaluation.fit_cache import FitCache
from engine.evaluation.gallery_folder import load_galleries, load_known_views
from engine.evaluation.rates import recognition_rates
from engine.evaluation.recognition_eval import distance_matrix, engine_distances, fit_gallery
from engine.matching.fit import fit_image
from engine.pose.choice import choice_cost, prior_factor
from engine.pose.coarse import Candidate
from engine.pose.local_search import refine_candidate
from engine.pose.search import recover_pose
from engine.pose.work_frame import make_work_frame
from engine.templates.registry import get_template

CAR_TEMPLATES = ("compact", "sedan", "suv", "pickup")
MIRROR_M = 0.2  # ApolloCar3D's width is mirror to mirror; the body is about this much narrower


def true_shape(template, dims_lwh, tag: str):
    """``template`` stretched along x, y, z to the car's length, body width and height."""
    L, W, H = template.dimensions_m
    s = np.array([dims_lwh[0] / L, (dims_lwh[1] - MIRROR_M) / W, dims_lwh[2] / H])

    return Template(
        template.id,
        template.category,
        template.render.scaled(s, f"{template.render.key}:true-{tag}"),
        template.search.scaled(s, f"{template.search.key}:true-{tag}"),
        template.source,
        template.meta,
    )


def class_at_truth(root: Path) -> list[dict]:
    """Table 1's rows: per image its category, the class won from the true pose and the search's."""
    man = json.loads((root / "manifest.json").read_text())
    vehicles = {v["vehicle_id"]: v for v in man["vehicles"]}
    rows = []
    for rec in man["images"]:
        veh = vehicles[rec["vehicle_id"]]
        img = read_image(root / rec["file"]).astype(np.float32)
        H, W = img.shape[:2]
        k = rec["intrinsics"]
        K = Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], W, H)
        wf = make_work_frame(img, K, tuple(rec["bbox"]))
        R, t = np.array(rec["pose"]["R"]), np.array(rec["pose"]["t"])
        costs = {}
        for tid in CAR_TEMPLATES:
            tpl = get_template(tid)
            start = Pose(R, t * tpl.dimensions_m[0] / veh["dims_lwh_m"][0])
            got = refine_candidate(Candidate(tpl, start, None, 0.0), wf, levels=(0, 1))
            costs[tid] = choice_cost(img, K, got) * prior_factor(got, wf)
        searched = recover_pose(img, K, bbox=rec["bbox"]).model
        rows.append(
            {
                "category": veh["category"],
                "at_truth": min(costs, key=costs.get),
                "searched": searched,
                "lh": veh["dims_lwh_m"][0] / veh["dims_lwh_m"][2],
            }
        )
    return rows


def recognition_ceiling(root: Path, cache_dir: str) -> dict[str, float]:
    """Table 2: rank-1 at gallery size 1 of the full method for the three kinds of fit."""
    g = load_galleries(root)
    labels = np.asarray(g.labels)
    vehicles = {v["vehicle_id"]: v for v in json.loads((root / "manifest.json").read_text())["vehicles"]}
    vid = [g.vehicle_ids[lab] for lab in labels]
    shaped = {v: true_shape(get_template(vehicles[v]["category"]), vehicles[v]["dims_lwh_m"], v) for v in set(vid)}
    known = load_known_views(g)
    images = [read_image(p) for p in g.paths]
    cache = FitCache(cache_dir)

    def at_truth(i, model):
        kw = known[g.image_names()[i]].fit_kwargs(images[i].shape[1], images[i].shape[0])
        return fit_image(images[i], g.spectrum, **{**kw, "model": model})

    fits = {
        "(a) searched": fit_gallery(g, cache, boxes={}).fits,
        "(b) searched, category template": [
            fit_image(im, g.spectrum, model=vehicles[v]["category"]) for im, v in zip(images, vid)
        ],
        "(c) searched, true-shape template": [fit_image(im, g.spectrum, model=shaped[v]) for im, v in zip(images, vid)],
        "(d) true pose, category template": fit_gallery(g, cache, known=known, boxes={}).fits,
        "(e) true pose, true-shape template": [at_truth(i, shaped[v]) for i, v in enumerate(vid)],
    }
    out = {}
    for name, fs in fits.items():
        out[name] = recognition_rates(
            distance_matrix(len(fs), engine_distances(fs, "full")), labels, [1]
        ).rank1_by_gallery_size[1]
    return out


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--data", default=str(shared_data()))
    ap.add_argument(
        "--cache-dir", default=os.environ.get("VMATCH_CACHE_DIR") or str(Path("~/.cache/vmatch/fits").expanduser())
    )
    ap.add_argument("--skip-recognition", action="store_true")
    a = ap.parse_args()
    apollo = Path(a.data) / "apollo-dev"

    rows = class_at_truth(apollo / "pose")
    print("1. apollo-dev/pose: right class (of the manifest's category), 40 images")
    print(
        f"{'category':>9} {'n':>3} {'L/H range':>11} {'search':>7} {'from the true pose':>19}"
        "   chosen from the true pose"
    )
    for cat in sorted({r["category"] for r in rows}):
        rs = [r for r in rows if r["category"] == cat]
        lh = [r["lh"] for r in rs]
        chosen = {t: sum(r["at_truth"] == t for r in rs) for t in CAR_TEMPLATES}
        print(
            f"{cat:>9} {len(rs):>3} {min(lh):5.2f}-{max(lh):4.2f} {sum(r['searched'] == cat for r in rs):>7} "
            f"{sum(r['at_truth'] == cat for r in rs):>19}   " + ", ".join(f"{t} {n}" for t, n in chosen.items() if n)
        )
    print(
        f"{'all':>9} {len(rows):>3} {'':>11} {sum(r['searched'] == r['category'] for r in rows):>7} "
        f"{sum(r['at_truth'] == r['category'] for r in rows):>19}"
    )
    if a.skip_recognition:
        return
    print("\n2. apollo-dev/galleries: full method, rank-1 at gallery size 1 (located, no boxes)")
    for name, v in recognition_ceiling(apollo / "galleries", a.cache_dir).items():
        print(f"{name:>36}  {100 * v:5.1f} %")


if __name__ == "__main__":
    run(main)
