"""Model determination and pose recovery (Hou et al. Eq. 1.1) on our renderer's images."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import InputError, NoVehicleFound
from engine.core.mesh import LabeledMesh
from engine.pose import make_work_frame, recover_pose
from engine.pose.coarse import Candidate, flip_azimuths
from engine.pose.library import aimed_pose, view_library
from engine.pose.local_search import refine_candidate
from engine.pose.model_edges import model_edges, visible_points
from engine.pose.scoring import robust_score
from engine.render.renderer import get_renderer
from engine.sim.pose_cases import angle_error_deg, random_case
from engine.templates.registry import get_template, list_templates


@pytest.fixture(scope="module")
def templates():
    return list_templates()


@pytest.fixture(scope="module")
def case(templates):
    return random_case(np.random.default_rng(3), templates, 320, 240)


# ---- exception -------------------------------------------------------------------------


def test_tiny_image_is_an_input_error(templates):
    with pytest.raises(InputError, match="at least 32"):
        recover_pose(np.zeros((20, 40, 3), np.float32), Intrinsics.default(40, 20), templates=templates)


@pytest.mark.parametrize("bbox", [(300, 10, 50, 50), (-40, 0, 30, 30), (10, 10, 0, 20), ("a", 1, 2, 3)])
def test_bad_bbox_is_an_input_error(case, bbox):
    with pytest.raises(InputError):
        recover_pose(case.image, case.K, bbox=bbox)


@pytest.mark.slow
def test_blank_image_has_no_vehicle(templates):
    img = np.full((120, 160, 3), 0.4, np.float32)
    with pytest.raises(NoVehicleFound, match="no vehicle found"):
        recover_pose(img, Intrinsics.default(160, 120), bbox=(40, 30, 80, 50), templates=templates)
    with pytest.raises(NoVehicleFound):
        recover_pose(img, Intrinsics.default(160, 120), templates=templates)


# ---- cardinality -----------------------------------------------------------------------


def test_estimate_fields(case, templates):
    est = recover_pose(case.image, case.K, bbox=case.bbox, templates=templates)
    assert set(est.model_scores) == {t.id for t in templates}
    assert est.model == min(est.model_scores, key=est.model_scores.get)
    assert all(np.isfinite(v) and v >= 0 for v in est.model_scores.values())
    assert set(est.timings_ms) == {"model_selection", "pose"}
    # Scores are the robust distance times the shading factor (>= 1): the chosen model's is
    # its robust distance at least, and its cost in work-frame px is in the details.
    assert est.chamfer_px >= 0 and est.model_scores[est.model] >= est.chamfer_robust_px - 1e-9
    assert est.details["choice_cost"] == pytest.approx(est.model_scores[est.model] * est.details["work_scale"])
    # The winner has the lowest cost, so the best answer at another azimuth costs no less.
    assert est.details["rival_cost"] >= est.details["choice_cost"]
    assert 0.0 <= est.details["confidence"] <= 1.0
    # Front or rear: the end seen, how sure, and the twin of the other end it was weighed against.
    fr, twin = est.details["front_rear"], est.details["twin"]
    assert fr["view"] in ("front", "rear", "side") and 0.0 <= fr["p"] <= 1.0
    assert twin is not None and twin["cost"] >= 0
    assert (
        min(
            angle_error_deg(twin["pose"].azimuth_deg, est.pose.azimuth_deg + 180),
            angle_error_deg(twin["pose"].azimuth_deg, 180 - est.pose.azimuth_deg),
        )
        <= 45
    )
    # The answer kept is the likelier end (a winner the decision turned round has p 1 - p').
    assert fr["p"] >= 0.5 and isinstance(est.details["turned_round"], bool)
    x, y, w, h = est.bbox
    gx, gy, gw, gh = case.bbox
    assert abs(x - gx) < 0.15 * gw and abs(w - gw) < 0.2 * gw and abs(h - gh) < 0.2 * gh


def test_flip_alternatives():
    assert flip_azimuths(30.0) == [150.0, 210.0, 330.0]
    assert flip_azimuths(0.0) == [180.0, 180.0, 0.0]


# ---- feature: the geometry of visible edges --------------------------------------------


def test_box_shows_nine_of_its_twelve_edges():
    box = trimesh.creation.box((4.0, 1.8, 1.4))
    box.apply_translation((0, 0, 0.7))
    mesh = LabeledMesh("test:box", box.vertices, box.faces, np.zeros(len(box.faces), np.int8))
    me = model_edges(mesh)
    K = Intrinsics.default(160, 120)
    pose = look_at(30.0, 20.0, 12.0, (0, 0, 0.7))
    idx = visible_points(me, pose, K, get_renderer().render(mesh, pose, K).depth)
    P = me.points[idx]
    # The edge a point lies on: the two box coordinates at their extremes.
    lo, hi = np.array([-2, -0.9, 0.0]), np.array([2, 0.9, 1.4])
    at = np.where(np.abs(P - lo) < 1e-6, -1, np.where(np.abs(P - hi) < 1e-6, 1, 0))
    edges = {tuple(r) for r in at}
    assert len(edges) == 9
    # The three edges of the hidden corner (rear, right, bottom) are culled.
    for hidden in ((-1, -1, 0), (-1, 0, -1), (0, -1, -1)):
        assert hidden not in edges


def test_view_library_cache_round_trip(tmp_path, monkeypatch):
    from engine.pose import library as pose_library

    monkeypatch.setattr(pose_library, "_cache_root", None)  # set_cache_dir, undone after the test
    pose_library.set_cache_dir(tmp_path)
    mesh = get_template("compact").search
    monkeypatch.setattr(pose_library, "_libs", {})
    built = view_library(mesh)
    files = list((tmp_path / "pose_library").glob("*.npz"))
    assert len(files) == 1
    monkeypatch.setattr(pose_library, "_libs", {})
    loaded = view_library(mesh)
    assert loaded is not built
    np.testing.assert_array_equal(loaded.point_idx, built.point_idx)
    np.testing.assert_allclose(loaded.norm_uv, built.norm_uv)
    assert built.n_views == 36 * 6 and np.all(built.weight.sum(1) > 50)


def test_aimed_pose_puts_the_target_where_asked():
    K = Intrinsics.default(320, 240)
    p = aimed_pose(60.0, 15.0, 10.0, np.array([0, 0, 0.7]), K, (250.0, 90.0))
    from engine.core.camera import project

    uv, _ = project(np.array([[0, 0, 0.7]]), p, K)
    assert np.allclose(uv[0], (250.0, 90.0), atol=1e-6)
    assert p.azimuth_deg == pytest.approx(60.0, abs=0.5) and p.elevation_deg == pytest.approx(15.0, abs=0.5)


# ---- feature: round trips --------------------------------------------------------------


def test_local_search_returns_to_the_true_pose(case):
    """Round trip: start 6 deg and 5 % off the rendered pose; the local search comes back."""
    tpl = case.template
    wf = make_work_frame(case.image, case.K, case.bbox)
    # Keep the vehicle where it is in the image: aim at the box centre.
    start = aimed_pose(
        case.pose.azimuth_deg + 6,
        case.pose.elevation_deg - 4,
        case.pose.distance_m * 1.05,
        np.array([0, 0, tpl.dimensions_m[2] / 2]),
        wf.K,
        (wf.box[0] + wf.box[2] / 2, wf.box[1] + wf.box[3] / 2),
    )
    before = robust_score(tpl, start, wf)
    out = refine_candidate(Candidate(tpl, start, before, 0.0), wf)
    assert out.score.robust < before.robust
    assert angle_error_deg(out.pose.azimuth_deg, case.pose.azimuth_deg) < 2.5
    assert abs(out.pose.elevation_deg - case.pose.elevation_deg) < 3.0
    assert abs(out.pose.distance_m / case.pose.distance_m - 1) < 0.03


def test_polish_never_worsens_and_closes_in(case):
    """The winner's polish (every visible point): from 3 deg off it lowers the robust distance
    and lands nearer the rendered pose; from its own result it never raises the distance."""
    from engine.pose.in_box import polish

    tpl = case.template
    wf = make_work_frame(case.image, case.K, case.bbox)
    start = aimed_pose(
        case.pose.azimuth_deg + 3,
        case.pose.elevation_deg - 2,
        case.pose.distance_m,
        np.array([0, 0, tpl.dimensions_m[2] / 2]),
        wf.K,
        (wf.box[0] + wf.box[2] / 2, wf.box[1] + wf.box[3] / 2),
    )
    off = Candidate(tpl, start, robust_score(tpl, start, wf), 0.0)
    out = polish(off, wf)
    assert out.score.robust < off.score.robust
    assert angle_error_deg(out.pose.azimuth_deg, case.pose.azimuth_deg) < 3.0
    again = polish(out, wf)
    assert again.score.robust <= out.score.robust


@pytest.mark.slow
def test_synthetic_accuracy(templates):
    """20 random cluttered, noisy, randomly lit 320x240 renders (full azimuth circle,
    elevation 5-35 deg, 35-80 % of the width, off-centre), bbox given: template and pose.
    bench/bench_fit.py runs the 100-image version (the lead's targets: >= 90 % template,
    median azimuth <= 5 deg, >= 95 % within 15 deg, median elevation <= 3 deg)."""
    rng = np.random.default_rng(2024)
    right, az_err, el_err = [], [], []
    for _ in range(20):
        c = random_case(rng, templates, 320, 240)
        est = recover_pose(c.image, c.K, bbox=c.bbox, templates=templates)
        right.append(est.model == c.template.id)
        az_err.append(angle_error_deg(est.pose.azimuth_deg, c.pose.azimuth_deg))
        el_err.append(abs(est.pose.elevation_deg - c.pose.elevation_deg))
    az_err = np.array(az_err)
    assert np.mean(right) >= 0.8
    assert np.median(az_err) <= 5.0
    assert np.mean(az_err <= 15) >= 0.85
    assert np.median(el_err) <= 3.0


@pytest.fixture(scope="module")
def gallery_set(tmp_path_factory):
    from engine.sim.galleries import simulate_gallery_set

    return simulate_gallery_set(tmp_path_factory.mktemp("gallery") / "set")


@pytest.mark.parametrize("name", ["v0_sedan_red/v0_sedan_red_0.png", "v8_suv_green/v8_suv_green_2.png"])
@pytest.mark.slow
def test_dark_paint_beside_saturated_clutter(gallery_set, name):
    """Two synthetic gallery images (a small red sedan, a dark green SUV) where, with Canny's
    usual budget (strong fraction 0.11), the clutter's strong edges pushed the body's window
    and panel lines below the threshold and a wrong template won (an SUV 88 deg off, a
    compact 24 deg off); the work frame's WORK_STRONG_FRACTION keeps them (measured: right
    template, azimuth 1.0 deg off each)."""
    import json

    from engine.core.camera import Pose
    from engine.core.imageio import read_image

    rec = next(r for r in json.loads((gallery_set / "manifest.json").read_text())["images"] if r["file"] == name)
    img = read_image(gallery_set / name)
    K = Intrinsics.default(img.shape[1], img.shape[0])
    est = recover_pose(img, K, bbox=rec["bbox"])
    assert est.model == rec["template"]
    assert angle_error_deg(est.pose.azimuth_deg, Pose.from_dict(rec["pose"]).azimuth_deg) < 5
