"""engine.handover.assignment: timing gates, Hungarian assignment with "no match", the folder loader."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.handover.assignment import Gate, Vehicle, assign, handover_dir, load_handover_dir, match_handover, read_crop
from engine.handover.signatures import compute_signatures


def _accuracy(result, truth) -> float:
    got = {a["template"]: a["candidate"] for a in result["assignments"]}
    return sum(got.get(t) == c for t, c in truth.items()) / len(truth)


# --- gates ---------------------------------------------------------------------------------


def test_gate_worked_number_of_the_docstring():
    g = Gate(500, 40, 130, 0.3)
    v = g.implied_speed(np.array([100.0]), np.array([77.5]))
    assert v[0, 0] == pytest.approx(80.0)
    assert g.mask([100.0], [90.0], [77.5])[0, 0]
    assert not g.mask([100.0], [130.0], [77.5])[0, 0]  # 80 is 38 % below a measured 130
    assert Gate(500, 40, 130, 0.0).mask([100.0], [130.0], [77.5])[0, 0]  # 0 turns it off


def test_absolute_limits_and_causality():
    g = Gate(500, 40, 130, 0.0)
    # left 10 s before (180 km/h), 30 s (60), 60 s (30), after the template entered (impossible)
    m = g.mask([100.0], [60.0], [90.0, 70.0, 40.0, 101.0])
    assert m.tolist() == [[False, True, False, False]]


@pytest.mark.parametrize(
    "kw",
    [
        {"camera_distance_m": 0},
        {"v_min_kmh": 50, "v_max_kmh": 40},
        {"speed_tolerance": -0.1},
        {"v_min_kmh": float("nan")},
        {"camera_distance_m": float("inf")},
    ],
)
def test_bad_gate_parameters_are_input_errors(kw):
    with pytest.raises(InputError):
        Gate(**kw)


# --- assignment ----------------------------------------------------------------------------


def test_assignment_maximises_the_sum_not_greedy():
    score = np.array([[0.9, 0.8], [0.85, 0.1]])
    res = assign(score, np.ones((2, 2), bool))
    assert [(r, c) for r, c, _ in res.pairs] == [(0, 1), (1, 0)]
    assert res.unmatched == []


def test_gated_out_and_negative_rows_stay_unmatched_without_crashing():
    score = np.array([[0.7, 0.2], [np.inf, -np.inf], [-0.5, -0.2]])
    feasible = np.array([[True, True], [False, False], [True, True]])
    res = assign(score, feasible)
    assert [(r, c) for r, c, _ in res.pairs] == [(0, 0)]
    assert res.unmatched == [1, 2]
    empty = assign(np.full((3, 0), np.nan), np.zeros((3, 0), bool))
    assert empty.pairs == [] and empty.unmatched == [0, 1, 2]
    assert assign(np.zeros((0, 4)), np.zeros((0, 4), bool)).pairs == []


def test_large_no_match_cost_matches_as_many_as_possible():
    score = np.array([[-3.0, -1.0], [-2.0, -9.0]])
    res = assign(score, np.ones((2, 2), bool), no_match_cost=1e6)
    assert [(r, c) for r, c, _ in res.pairs] == [(0, 1), (1, 0)]


def test_more_templates_than_candidates():
    res = assign(np.array([[0.9], [0.8], [0.7]]), np.ones((3, 1), bool))
    assert [(r, c) for r, c, _ in res.pairs] == [(0, 0)] and res.unmatched == [1, 2]


# --- whole handover on real layouts --------------------------------------------------------


def test_cycles_dev_tunnel_accuracy(shared_data):
    root = shared_data / "cycles-dev" / "tunnel"
    hs = load_handover_dir(root)
    assert len(hs.templates) == 30 and len(hs.candidates) == 30
    assert all(hs.truth[t.id] == t.id for t in hs.templates)  # no truth.json: equal ids
    four = handover_dir(root, directions=4)
    two = handover_dir(root, directions=2)
    # Measured 0.633 (4 directions) and 0.667 (2); chance inside the gate is about 0.15.
    assert _accuracy(four, hs.truth) >= 0.55
    assert _accuracy(two, hs.truth) >= 0.55
    assert len(four["assignments"]) + len(four["unmatched"]) == 30


def test_ids_are_never_used_for_matching(shared_data, tmp_path):
    """Renaming every vehicle (other ids per camera, truth.json) changes no assignment."""
    src = shared_data / "cycles-dev" / "tunnel"
    timing = json.loads((src / "timing.json").read_text())
    new_timing = {"camera_distance_m": timing["camera_distance_m"], "vehicles": {}}
    name1, name2 = {}, {}
    for cam in ("cam1", "cam2"):
        (tmp_path / cam).mkdir()
    for k, vid in enumerate(sorted(timing["vehicles"])):
        rec = timing["vehicles"][vid]
        name1[vid], name2[vid] = f"z{(k * 7919) % 1000:03d}", f"q{(k * 104729) % 1000:03d}"
        shutil.copy(src / "cam1" / f"{vid}.png", tmp_path / "cam1" / f"{name1[vid]}.png")
        shutil.copy(src / "cam2" / f"{vid}.png", tmp_path / "cam2" / f"{name2[vid]}.png")
        new_timing["vehicles"][name1[vid]] = {"t_exit_cam1": rec["t_exit_cam1"]}
        new_timing["vehicles"][name2[vid]] = {
            "t_enter_cam2": rec["t_enter_cam2"],
            "speed_kmh_cam2": rec["speed_kmh_cam2"],
        }
    truth = {name2[v]: name1[v] for v in timing["vehicles"]}
    (tmp_path / "timing.json").write_text(json.dumps(new_timing))
    (tmp_path / "truth.json").write_text(json.dumps(truth))
    renamed = handover_dir(tmp_path)
    original = handover_dir(src)
    expected = sorted((name2[a["template"]], name1[a["candidate"]]) for a in original["assignments"])
    assert sorted((a["template"], a["candidate"]) for a in renamed["assignments"]) == expected
    assert load_handover_dir(tmp_path).truth == truth


def test_real_two_camera_pair_prefers_the_same_vehicle(shared_data):
    """Vehicle-Rear (real photos): each cam2 frame of the VW Gol scores highest against a cam1
    frame of it, not against 10 other vehicles' crops (from the cycles-dev tunnel)."""
    rear = shared_data / "vehicle-rear"
    others = sorted((shared_data / "cycles-dev" / "tunnel" / "cam1").glob("*.png"))[:10]
    cands = [Vehicle(f"gol{i}", 0.0, path=rear / f"car1_{i}.png") for i in (1, 2, 3)]
    cands += [Vehicle(p.stem, 0.0, path=p) for p in others]
    for i in (1, 2, 3):
        tpl = [Vehicle("probe", 22.5, 80.0, path=rear / f"car2_{i}.png")]
        res = match_handover(tpl, cands, Gate(500, 40, 130, 0.3))
        assert res["assignments"][0]["candidate"].startswith("gol")


# --- bad folders ---------------------------------------------------------------------------


def _tiny_folder(tmp_path, timing):
    import cv2

    for cam in ("cam1", "cam2"):
        (tmp_path / cam).mkdir(parents=True, exist_ok=True)
        ramp = np.add.outer(np.arange(40), np.arange(50)).astype(np.uint8) * 2  # not flat
        cv2.imwrite(str(tmp_path / cam / "v1.png"), ramp)
    (tmp_path / "timing.json").write_text(timing if isinstance(timing, str) else json.dumps(timing))
    return tmp_path


@pytest.mark.parametrize(
    "timing",
    [
        "{not json",
        [],
        {"vehicles": []},
        {"vehicles": {"v1": {"t_exit_cam1": 1.0}}},  # cam2's v1 lacks its fields
        {"vehicles": {"v1": {"t_exit_cam1": 1.0, "t_enter_cam2": 30.0, "speed_kmh_cam2": "fast"}}},
        '{"vehicles": {"v1": {"t_exit_cam1": 1.0, "t_enter_cam2": 30.0, "speed_kmh_cam2": NaN}}}',
        {"vehicles": {"v1": {"t_exit_cam1": 1.0, "t_enter_cam2": 30.0, "speed_kmh_cam2": -5}}},
        {"camera_distance_m": -1, "vehicles": {"v1": {"t_exit_cam1": 1.0, "t_enter_cam2": 30.0, "speed_kmh_cam2": 60}}},
    ],
)
def test_bad_timing_is_an_input_error(tmp_path, timing):
    root = _tiny_folder(tmp_path, timing)
    with pytest.raises(InputError):
        load_handover_dir(root)


def test_missing_parts_of_the_folder_are_input_errors(tmp_path):
    with pytest.raises(InputError):
        load_handover_dir(tmp_path / "nope")
    with pytest.raises(InputError):
        load_handover_dir(tmp_path)  # no cam1/cam2
    root = _tiny_folder(
        tmp_path, {"vehicles": {"v1": {"t_exit_cam1": 1.0, "t_enter_cam2": 30.0, "speed_kmh_cam2": 60}}}
    )
    assert handover_dir(root)["assignments"][0]["candidate"] == "v1"
    (root / "timing.json").unlink()
    with pytest.raises(InputError):
        load_handover_dir(root)


def test_crop_under_eight_pixels_is_an_input_error(tmp_path):
    import cv2

    p = tmp_path / "tiny.png"
    cv2.imwrite(str(p), np.zeros((6, 30), np.uint8))
    with pytest.raises(InputError):
        read_crop(p)
    with pytest.raises(InputError):
        match_handover(
            [Vehicle("t", 1.0, 60.0, signature=np.zeros((4, 100)))],
            [Vehicle("c", 0.0, signature=compute_signatures(np.zeros((20, 20))))],
            Gate(),
        )
