"""Camera and pose maths: worked numbers, round trips, errors, and agreement with the renderer."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from engine.core.camera import Intrinsics, Pose, gl_projection, look_at, project, rodrigues
from engine.core.errors import InputError
from engine.core.mesh import LabeledMesh
from engine.render.renderer import get_renderer
from engine.templates.loft import box


def _box_mesh(key="camera-test-box", lo=(-2.0, -0.9, 0.0), hi=(2.0, 0.9, 1.5)) -> LabeledMesh:
    V, F = box(lo, hi)
    return LabeledMesh(key, V, F, np.zeros(len(F), np.int8))


# ---- worked numbers of the docstrings ------------------------------------------------------


def test_look_at_front_worked_number():
    p = look_at(0, 0, 10)
    assert np.allclose(p.R, [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-12)
    assert np.allclose(p.t, [0, 0, 10])
    assert np.allclose(p.camera_center, [10, 0, 0])


def test_default_intrinsics_worked_number():
    K = Intrinsics.default(640, 480)
    assert (K.fx, K.fy, K.cx, K.cy, K.width, K.height) == (768, 768, 319.5, 239.5, 640, 480)
    assert np.allclose(K.K, [[768, 0, 319.5], [0, 768, 239.5], [0, 0, 1]])


def test_origin_projects_to_the_image_centre():
    uv, z = project(np.zeros((1, 3)), look_at(0, 0, 10), Intrinsics.default(640, 480))
    assert np.allclose(uv, [[319.5, 239.5]]) and np.allclose(z, [10])


def test_left_is_image_right_seen_from_the_front():
    K = Intrinsics.default(640, 480)
    uv, _ = project(np.array([[0, 1.0, 0], [0, 0, 1.0]]), look_at(0, 0, 10), K)
    assert uv[0, 0] > 319.5  # +y (vehicle's left) is image right from the front
    assert uv[1, 1] < 239.5  # +z is image up


def test_rodrigues_worked_number_and_opencv_agreement():
    assert np.allclose(rodrigues([0, 0, math.pi / 2]) @ [1, 0, 0], [0, 1, 0])
    rng = np.random.default_rng(1)
    for _ in range(5):
        r = rng.normal(size=3)
        assert np.allclose(rodrigues(r), cv2.Rodrigues(r)[0], atol=1e-12)
    assert np.allclose(rodrigues([0, 0, 0]), np.eye(3))


# ---- round trips -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "az,el,d", [(0, 0, 10), (37.5, 12, 9.4), (90, 5, 20), (180, 30, 7), (271.2, 60, 15), (359.9, 1, 50)]
)
def test_look_at_round_trip(az, el, d):
    for target in ((0, 0, 0), (0, 0, 0.8), (0.3, -0.2, 1.5)):
        p = look_at(az, el, d, target=target)
        assert p.azimuth_deg == pytest.approx(az % 360, abs=1e-9)
        assert p.elevation_deg == pytest.approx(el, abs=1e-9)
        assert p.distance_m == pytest.approx(d, rel=1e-12)
        # A rotation with no roll: the image x axis is horizontal, image up is world up.
        assert np.allclose(p.R @ p.R.T, np.eye(3), atol=1e-12) and np.linalg.det(p.R) == pytest.approx(1)
        assert abs(p.R[0, 2]) < 1e-12 and p.R[1, 2] < 0
        # The target projects to the principal point.
        K = Intrinsics.default(320, 240)
        uv, z = project(np.array([target], float), p, K)
        assert np.allclose(uv, [[K.cx, K.cy]], atol=1e-9) and z[0] > 0


def test_negative_azimuth_wraps():
    assert look_at(-30, 10, 9).azimuth_deg == pytest.approx(330)


def test_roll_turns_the_image_clockwise():
    K = Intrinsics.default(320, 240)
    X = np.array([[0, 1.0, 0]])  # image right of the centre seen from the front
    uv0, _ = project(X, look_at(0, 0, 10), K)
    uv1, _ = project(X, look_at(0, 0, 10, roll_deg=10), K)
    assert uv1[0, 1] > uv0[0, 1]  # it moved down: clockwise on screen (y down)
    assert look_at(0, 0, 10, roll_deg=10).distance_m == pytest.approx(10)


def test_pose_dict_round_trip():
    p = look_at(123, 17, 11, target=(0, 0, 0.7))
    q = Pose.from_dict(p.to_dict())
    assert np.allclose(q.R, p.R) and np.allclose(q.t, p.t)
    r = Pose.from_dict({"azimuth_deg": 123, "elevation_deg": 17, "distance_m": 11, "target": [0, 0, 0.7]})
    assert np.allclose(r.R, p.R) and np.allclose(r.t, p.t)
    s = Pose.parse('{"R": [[0, 1, 0], [0, 0, -1], [-1, 0, 0]], "t": [0, 0, 10]}')
    assert s.azimuth_deg == pytest.approx(0) and s.distance_m == pytest.approx(10)


def test_from_dict_reorthonormalises_rounded_matrices():
    p = look_at(40, 20, 9)
    R = np.round(p.R, 4)
    q = Pose.from_dict({"R": R.tolist(), "t": p.t.tolist()})
    assert np.allclose(q.R @ q.R.T, np.eye(3), atol=1e-12)


# ---- Intrinsics.scaled / cropped ---------------------------------------------------------


def test_scaled_and_cropped_agree_with_projection():
    K = Intrinsics(800, 780, 311.2, 245.7, 640, 480)
    p = look_at(25, 10, 12, target=(0, 0, 0.7))
    X = np.random.default_rng(0).uniform(-2, 2, size=(20, 3))
    uv, _ = project(X, p, K)
    uv_s, _ = project(X, p, K.scaled(0.5))
    assert np.allclose(uv_s, (uv + 0.5) * 0.5 - 0.5)
    assert (K.scaled(0.5).width, K.scaled(0.5).height) == (320, 240)
    uv_c, _ = project(X, p, K.cropped(100, 50, 200, 150))
    assert np.allclose(uv_c, uv - [100, 50])
    assert (K.cropped(100, 50, 200, 150).width, K.cropped(100, 50, 200, 150).height) == (200, 150)


def test_cropped_render_is_the_crop_of_the_full_render():
    r, mesh = get_renderer(), _box_mesh()
    p = look_at(30, 15, 10, target=(0, 0, 0.75))
    K = Intrinsics.default(160, 120)
    full = r.render(mesh, p, K)
    crop = r.render(mesh, p, K.cropped(40, 30, 80, 60))
    assert np.array_equal(crop.mask, full.mask[30:90, 40:120])
    assert np.allclose(crop.depth[crop.mask], full.depth[30:90, 40:120][crop.mask], rtol=1e-4)


def test_scaled_render_bbox_follows_the_pixel_centre_rule():
    r, mesh = get_renderer(), _box_mesh()
    p = look_at(30, 15, 10, target=(0, 0, 0.75))
    K = Intrinsics.default(320, 240)
    x, y, w, h = r.render(mesh, p, K).bbox
    xs, ys, ws, hs = r.render(mesh, p, K.scaled(0.5)).bbox
    # Left/top edges map by u' = (u + 0.5) * s - 0.5 up to a pixel of rasterisation.
    assert abs(xs - ((x + 0.5) * 0.5 - 0.5)) <= 1 and abs(ys - ((y + 0.5) * 0.5 - 0.5)) <= 1
    assert abs(ws - w * 0.5) <= 1.5 and abs(hs - h * 0.5) <= 1.5


def test_project_matches_the_rendered_bbox():
    r, mesh = get_renderer(), _box_mesh()
    K = Intrinsics.default(200, 150)
    for az, el in ((0, 0), (45, 20), (200, 35)):
        p = look_at(az, el, 11, target=(0, 0, 0.75))
        uv, _ = project(mesh.vertices, p, K)
        x, y, w, h = r.render(mesh, p, K).bbox
        # Covered pixel centres lie inside the projected extremes, by less than a pixel and a
        # half (a sharp corner's tip may fall between two pixel centres).
        assert 0 <= x - uv[:, 0].min() <= 1.5 and 0 <= uv[:, 0].max() - (x + w - 1) <= 1.5
        assert 0 <= y - uv[:, 1].min() <= 1.5 and 0 <= uv[:, 1].max() - (y + h - 1) <= 1.5


def test_gl_projection_maps_pixel_centres():
    K = Intrinsics(700, 690, 150.3, 101.7, 300, 200)
    P = gl_projection(K, 0.1, 500)
    for u, v, Z in ((0, 0, 5), (299, 199, 20), (150.3, 101.7, 1)):
        Xc = np.array([(u - K.cx) * Z / K.fx, (v - K.cy) * Z / K.fy, Z, 1.0])
        c = P @ Xc
        ndc = c[:3] / c[3]
        assert ndc[0] == pytest.approx((2 * u + 1) / K.width - 1)
        assert ndc[1] == pytest.approx(1 - (2 * v + 1) / K.height)
        assert -1 < ndc[2] < 1


# ---- exception -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    "d",
    [
        None,
        [1, 2],
        {},
        {"R": "abc", "t": [0, 0, 1]},
        {"R": [[1, 0, 0], [0, 1, 0]], "t": [0, 0, 1]},
        {"R": np.eye(3).tolist(), "t": [0, 1]},
        {"R": np.eye(3).tolist(), "t": [0, float("nan"), 1]},
        {"R": (2 * np.eye(3)).tolist(), "t": [0, 0, 1]},
        {"R": np.diag([1, 1, -1]).tolist(), "t": [0, 0, 1]},
        {"azimuth_deg": "x", "elevation_deg": 1, "distance_m": 3},
        {"azimuth_deg": 1, "elevation_deg": 1},
    ],
)
def test_pose_from_dict_errors(d):
    with pytest.raises(InputError):
        Pose.from_dict(d)


def test_pose_parse_bad_json():
    with pytest.raises(InputError, match="not valid JSON"):
        Pose.parse("{R: 1")


@pytest.mark.parametrize("args", [(0, 0, 0), (0, 0, -1), (0, 90, 5), (float("nan"), 0, 5), (0, 0, float("inf"))])
def test_look_at_errors(args):
    with pytest.raises(InputError):
        look_at(*args)


def test_look_at_on_target_errors():
    with pytest.raises(InputError, match="target"):
        look_at(0, 0, 5, target=(5, 0, 0))


@pytest.mark.parametrize("text", ["1,2,3", "a,b,c,d", "1,2,3,nan", "0,1,2,3", "1,-1,2,3"])
def test_intrinsics_parse_errors(text):
    with pytest.raises(InputError):
        Intrinsics.parse(text, 640, 480)


def test_intrinsics_parse_ok():
    K = Intrinsics.parse("700,710,300.5,200", 640, 480)
    assert K.to_dict() == {"fx": 700, "fy": 710, "cx": 300.5, "cy": 200}
