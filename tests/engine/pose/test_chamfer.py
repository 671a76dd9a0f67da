"""Average closest-point distance (Eq. 1.1), its robust variant, and the overlay."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.sh import sh_from_light
from engine.pose.chamfer import M2I_WEIGHT, draw_overlay, image_to_model, model_to_image, score_points
from engine.pose.edges import edge_map, orientation_bin
from engine.pose.scoring import score_pose
from engine.sim.synth import render_image
from engine.templates.registry import get_template


def _vertical_edge_map():
    img = np.zeros((60, 80, 3), np.float32)
    img[:, 10:] = 1.0  # one vertical step edge between columns 9 and 10
    return edge_map(img, truncate=10.0)


# ---- feature: the worked number of the module docstring --------------------------------


def test_eq_1_1_and_truncated_mean_worked_number():
    em = _vertical_edge_map()
    cols = np.flatnonzero(em.edges[30])
    assert len(cols) >= 1
    c = float(cols[0])
    # Points 0, 1, 2 and 30 px right of the edge pixel.
    uv = np.array([[c, 30], [c + 1, 30], [c + 2, 30], [c + 30, 30]], float)
    em_plain = edge_map(np.where(np.arange(80)[None, :, None] >= 10, 1.0, 0.0).repeat(60, 0).astype(np.float32))
    assert model_to_image(em_plain, uv, None, None) == pytest.approx(8.25, abs=0.05)
    assert model_to_image(em, uv, None, tau=10.0) == pytest.approx(3.25, abs=0.05)


def test_oriented_lookup_rejects_wrongly_oriented_edges():
    em = _vertical_edge_map()
    c = float(np.flatnonzero(em.edges[30])[0])
    uv = np.array([[c, 20.0], [c, 40.0]])
    along = orientation_bin(np.array([90.0, 90.0]))  # vertical model edge on a vertical image edge
    across = orientation_bin(np.array([0.0, 0.0]))  # horizontal model edge there
    assert model_to_image(em, uv, along, tau=10.0) == pytest.approx(0.0, abs=1e-6)
    assert model_to_image(em, uv, across, tau=10.0) == pytest.approx(10.0)


def test_off_image_points_cost_tau():
    em = _vertical_edge_map()
    uv = np.array([[-50.0, 10.0], [500.0, 10.0]])
    assert model_to_image(em, uv, None, tau=10.0) == pytest.approx(10.0)


def test_image_to_model_sees_unexplained_edges():
    em = _vertical_edge_map()
    c = float(np.flatnonzero(em.edges[30])[0])
    full = np.stack([np.full(60, c), np.arange(60.0)], 1)
    d_full, n_full = image_to_model(em, full, tau=10.0, region=(0, 0, 80, 60))
    assert d_full == pytest.approx(0.0) and n_full >= 60
    half = full[:30]  # the model explains only the top half of the edge
    d_half, _ = image_to_model(em, half, tau=10.0, region=(0, 0, 80, 60))
    assert d_half > 3.0
    s = score_points(em, half, orientation_bin(np.full(30, 90.0)), tau=10.0, region=(0, 0, 80, 60))
    assert s.m2i == pytest.approx(0.0, abs=1e-6) and s.robust == pytest.approx((1 - M2I_WEIGHT) * d_half)


# ---- feature: on a rendered vehicle ----------------------------------------------------


@pytest.fixture(scope="module")
def rendered():
    tpl = get_template("sedan")
    K = Intrinsics.default(320, 240)
    pose = look_at(40.0, 15.0, 11.0, (0.0, 0.0, 0.7))
    sh = np.repeat(sh_from_light([0.3, -0.6, -0.7], 0.8, 0.3), 3, axis=0)
    s = render_image(tpl, pose, K, [0.6, 0.15, 0.1], sh, background="clutter", noise_std=0.02, seed=4)
    return tpl, pose, K, s.image


def test_true_pose_scores_better_than_perturbed_ones(rendered):
    tpl, pose, K, img = rendered
    true = score_pose(img, tpl, pose, K)
    assert true.robust < 2.0 and true.plain < 3.0
    for az, el, d in ((50, 15, 11), (40, 25, 11), (40, 15, 12.5), (220, 15, 11)):
        worse = score_pose(img, tpl, look_at(az, el, d, (0.0, 0.0, 0.7)), K)
        assert worse.robust > true.robust + 0.5


def test_overlay_draws_the_edges_on_the_vehicle(rendered):
    tpl, pose, K, img = rendered
    ov = draw_overlay(img, tpl, pose, K)
    assert ov.shape == img.shape and ov.dtype == np.float32
    changed = np.any(np.abs(ov - img) > 1e-6, axis=2)
    assert changed.sum() > 200
    from engine.render.renderer import get_renderer

    mask = get_renderer().render(tpl.render, pose, K).mask
    near = np.zeros_like(mask)
    ys, xs = np.nonzero(mask)
    near[max(ys.min() - 3, 0) : ys.max() + 4, max(xs.min() - 3, 0) : xs.max() + 4] = True
    assert changed[near].sum() >= 0.98 * changed.sum()
    grey = draw_overlay(img[:, :, :1], tpl, pose, K)  # NIR images come back as RGB
    assert grey.shape == (240, 320, 3)
