"""Pose recovery on vehicles whose shape is not one of our templates (read in place from
../shared/data): Kenney toy meshes drawn by our renderer, path-traced Cycles renders of
them, real KITTI photos and the real vehicle-rear traffic-camera frames. The azimuth error is what is
measured (the template cannot
be right: these shapes are not ours).

KITTI conventions: ``engine.evaluation.kitti``.

Run with ``-s`` to print the per-set tables.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from engine.core.camera import Intrinsics
from engine.core.imageio import read_image
from engine.core.mesh import LabeledMesh, Template
from engine.evaluation.kitti import kitti_vehicles
from engine.evaluation.vehicle_rear import REAR_AZIMUTH_DEG, rear_frames
from engine.pose.search import recover_pose
from engine.sim.pose_cases import angle_error_deg, random_case
from engine.templates.registry import list_templates

pytestmark = pytest.mark.slow

# Plausible real lengths per Kenney model (the Cycles set's choice for its eight).
KENNEY_LENGTH = {
    "sedan": 4.7,
    "sedan-sports": 4.5,
    "hatchback-sports": 4.0,
    "taxi": 4.7,
    "police": 4.7,
    "suv": 4.7,
    "suv-luxury": 4.8,
    "van": 5.0,
    "truck": 5.3,
    "truck-flat": 5.3,
    "delivery": 7.0,
    "delivery-flat": 7.0,
    "garbage-truck": 8.0,
    "firetruck": 8.0,
    "ambulance": 6.0,
}


def kenney_template(folder, name: str) -> Template:
    """A Kenney OBJ as a template (Y-up, length along +Z per the kit's README), scaled to a
    real length, on the ground, centred; one part (its windows are only painted)."""
    scene = trimesh.load(folder / "obj" / f"{name}.obj", force="scene")
    m = trimesh.util.concatenate(list(scene.geometry.values()))
    V = np.asarray(m.vertices)[:, [2, 0, 1]]  # file (x, y up, z forward) -> (forward, left, up)
    V = V * (KENNEY_LENGTH[name] / np.ptp(V[:, 0]))
    V[:, :2] -= (V[:, :2].max(0) + V[:, :2].min(0)) / 2
    V[:, 2] -= V[:, 2].min()
    mesh = LabeledMesh(f"test:kenney:{name}", V, np.asarray(m.faces), np.zeros(len(m.faces), np.int8))
    return Template(f"kenney-{name}", "sedan", mesh, mesh, source="test")


def _run(cases, templates, label, confidences=None):
    errs = []
    for name, img, K, bbox, az in cases:
        est = recover_pose(img, K, bbox=bbox, templates=templates)
        e = angle_error_deg(est.pose.azimuth_deg, az)
        errs.append(e)
        if confidences is not None:
            confidences.append(est.details["confidence"])
        print(f"{label:7s} {name:42s} truth {az:6.1f} fit {est.pose.azimuth_deg:6.1f} err {e:5.1f} ({est.model})")
    errs = np.array(errs)
    print(
        f"{label}: n={len(errs)} median {np.median(errs):.1f} deg, within 20 deg {np.mean(errs <= 20):.0%}, "
        f"within 20 deg of the truth or its front/rear flip {np.mean((errs <= 20) | (errs >= 160)):.0%}"
    )
    return errs


@pytest.fixture(scope="module")
def templates():
    return list_templates()


# ---- feature: accuracy on foreign shapes -----------------------------------------------


def test_kitti_photos(shared_data, templates):
    """The three labelled vehicles of the two KITTI frames (34-69 m away, 30-43 px wide)."""
    images = {}
    cases = []
    for v in kitti_vehicles(shared_data / "kitti"):
        if v.image not in images:  # two labelled vehicles share a frame
            images[v.image] = read_image(v.image)
        img = images[v.image]
        H, W = img.shape[:2]
        cases.append((v.name, img, Intrinsics(*v.K, W, H), v.bbox, v.azimuth_deg))
    assert len(cases) == 3
    errs = _run(cases, templates, "kitti")
    assert np.mean(errs <= 20) >= 2 / 3  # measured: 2 or 3 of 3 (the 36 px car at 58 m flips)


def test_vehicle_rear_frames(shared_data, templates):
    """Six real rear views of one car by two traffic cameras, the roof (and for camera 2 the
    sides) cut off by the crop; boxes drawn by eye. Measured: 4 of 6 within 30 deg of the
    rear (all six were front or side views before the fit knew about cut-off vehicles)."""
    errs = []
    for f in rear_frames(shared_data / "vehicle-rear"):
        img = read_image(f.image)
        H, W = img.shape[:2]
        est = recover_pose(img, Intrinsics.default(W, H), bbox=f.bbox, templates=templates)
        errs.append(angle_error_deg(est.pose.azimuth_deg, REAR_AZIMUTH_DEG))
        print(f"rear    {f.name:42s} fit {est.pose.azimuth_deg:6.1f} el {est.pose.elevation_deg:5.1f} ({est.model})")
    assert sum(e <= 30 for e in errs) >= 3, errs


def test_cycles_galleries(shared_data, templates):
    """40 path-traced 640x480 renders of 8 Kenney vehicles (manifest poses, bboxes, K)."""
    root = shared_data / "cycles-dev" / "galleries"
    m = json.loads((root / "manifest.json").read_text())
    cases = []
    for rec in m["images"]:
        k = rec["intrinsics"]
        K = Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], rec["width"], rec["height"])
        cases.append((rec["file"], read_image(root / rec["file"]), K, rec["bbox"], rec["pose"]["azimuth_deg"]))
    conf: list[float] = []
    errs = _run(cases, templates, "cycles", conf)
    assert np.mean(errs <= 20) >= CYCLES_WITHIN_20
    assert np.mean((errs <= 20) | (errs >= 160)) >= CYCLES_AXIS_WITHIN_20
    # The confidence tells right fits from wrong ones and, in aggregate, matches the rate
    # (measured: right 0.61 vs wrong 0.51 on average; mean 0.57 for 55 % right).
    conf = np.array(conf)
    right = errs <= 20
    assert conf[right].mean() > conf[~right].mean()
    assert abs(conf.mean() - right.mean()) <= 0.15


def test_kenney_meshes_in_our_renderer(shared_data, templates):
    """All 15 Kenney meshes (toy proportions) drawn by our renderer over clutter, 2 views each."""
    folder = shared_data / "kenney-car-kit"
    rng = np.random.default_rng(17)
    cases = []
    for name in KENNEY_LENGTH:
        tpl = kenney_template(folder, name)
        for _ in range(2):
            c = random_case(rng, [tpl], 320, 240)
            cases.append((f"{name}", c.image, c.K, c.bbox, c.pose.azimuth_deg))
    errs = _run(cases, templates, "kenney")
    assert np.mean(errs <= 20) >= KENNEY_WITHIN_20
    assert np.mean((errs <= 20) | (errs >= 160)) >= KENNEY_AXIS_WITHIN_20


# Measured rates less a margin of about one case in ten (cycles: 55 % and 72 %; our renders
# of the Kenney meshes: 40 % and 57 %). A blind guess scores 11 % and 22 %.
CYCLES_WITHIN_20 = 0.45
CYCLES_AXIS_WITHIN_20 = 0.6
KENNEY_WITHIN_20 = 0.3
KENNEY_AXIS_WITHIN_20 = 0.45
