"""engine.sim.tunnel: the simulated tunnel's layout, conventions and timing."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.assignment import Gate, load_handover_dir
from engine.sim.tunnel import simulate_tunnel
from engine.sim.tunnel_scene import RIGS, camera_rotation, vehicle_pose


@pytest.fixture(scope="module")
def small_tunnel(tmp_path_factory):
    return simulate_tunnel(tmp_path_factory.mktemp("tunnel"), n_vehicles=10, seed=5, unpaired=4)


@pytest.mark.slow
def test_layout_ids_and_truth(small_tunnel):
    root = small_tunnel
    cam1 = sorted(p.stem for p in (root / "cam1").glob("*.png"))
    cam2 = sorted(p.stem for p in (root / "cam2").glob("*.png"))
    assert len(cam1) == 12 and len(cam2) == 12  # 10 seen by both, 2 + 2 by one camera only
    assert not set(cam1) & set(cam2)  # each camera names vehicles its own way
    truth = json.loads((root / "truth.json").read_text())
    assert len(truth) == 10 and set(truth) <= set(cam2) and set(truth.values()) <= set(cam1)
    timing = json.loads((root / "timing.json").read_text())
    assert timing["camera_distance_m"] == 500
    for vid in cam1:
        assert set(timing["vehicles"][vid]) == {"t_exit_cam1"}
    for vid in cam2:
        assert set(timing["vehicles"][vid]) == {"t_enter_cam2", "speed_kmh_cam2"}
    hs = load_handover_dir(root)
    assert sum(v is None for v in hs.truth.values()) == 2


def test_crops_are_grey_and_within_the_size_range(small_tunnel):
    import cv2

    for p in (small_tunnel / "cam1").glob("*.png"):
        img = cv2.imread(str(p), cv2.IMREAD_UNCHANGED)
        assert img.ndim == 2 and img.dtype == np.uint8
        assert 50 <= img.shape[1] <= 230 and 8 <= img.shape[0]
        assert 5 < img.mean() < 250 and img.std() > 3  # a vehicle, not a blank frame


def test_true_pairs_pass_the_default_gates(small_tunnel):
    hs = load_handover_dir(small_tunnel)
    gate = Gate(hs.camera_distance_m, 40, 130, 0.3)
    idx = {c.id: j for j, c in enumerate(hs.candidates)}
    m = gate.mask([t.time for t in hs.templates], [t.speed_kmh for t in hs.templates], [c.time for c in hs.candidates])
    for i, t in enumerate(hs.templates):
        if hs.truth[t.id] is not None:
            assert m[i, idx[hs.truth[t.id]]]


def test_manifest_poses_see_vehicles_from_behind_and_above(small_tunnel):
    man = json.loads((small_tunnel / "manifest.json").read_text())
    assert len(man["vehicles"]) == 14
    for rec in man["vehicles"]:
        for meta in rec["cams"].values():
            az, el = meta["pose"]["azimuth_deg"], meta["pose"]["elevation_deg"]
            assert 165 <= az <= 195 and 4 <= el <= 30


def test_camera_conventions_worked_number():
    # A vehicle straight ahead in cam1's lane line, 20 m down the road: image right is the
    # vehicle's right (-y), the camera is behind it (azimuth 180) and above it.
    rig = RIGS[0]
    pose = vehicle_pose(rig, np.array([rig.lateral_m, 20.0, 0.0]), 0.0)
    assert pose.azimuth_deg == pytest.approx(180.0, abs=1e-6)
    assert pose.elevation_deg == pytest.approx(np.degrees(np.arctan2(rig.height_m, 20.0)), abs=1e-6)
    R = camera_rotation(rig)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert (pose.R @ np.array([0.0, -1.0, 0.0]))[0] == pytest.approx(1.0)


def test_same_seed_same_images(tmp_path):
    a = simulate_tunnel(tmp_path / "a", n_vehicles=2, seed=9)
    b = simulate_tunnel(tmp_path / "b", n_vehicles=2, seed=9)
    for p in sorted((a / "cam2").glob("*.png")):
        assert p.read_bytes() == (b / "cam2" / p.name).read_bytes()
    assert (a / "timing.json").read_text() == (b / "timing.json").read_text()


def test_bad_sizes_are_input_errors(tmp_path):
    with pytest.raises(InputError):
        simulate_tunnel(tmp_path, n_vehicles=0)
