"""Image edges: auto-threshold Canny, orientations, (truncated, oriented) distance transforms."""

from __future__ import annotations

import numpy as np
import pytest

from engine.pose.edges import N_ORIENT, auto_canny, distance_transform, edge_map, orientation_bin, to_gray


def _rectangle(H=120, W=160, value=0.8, bg=0.2, noise=0.0, seed=0):
    img = np.full((H, W, 3), bg, np.float32)
    img[40:80, 50:110] = value
    if noise:
        img += np.random.default_rng(seed).normal(0, noise, img.shape).astype(np.float32)
    return np.clip(img, 0, 1)


# ---- smoke -----------------------------------------------------------------------------


def test_rectangle_edges_lie_on_its_border():
    em = edge_map(_rectangle())
    v, u = np.nonzero(em.edges)
    assert len(u) > 100
    # Every edge pixel is within 1.5 px of the rectangle's outline (rows 39.5/79.5, cols 49.5/109.5).
    d = np.minimum.reduce([np.abs(v - 39.5), np.abs(v - 79.5), np.abs(u - 49.5), np.abs(u - 109.5)])
    assert d.max() <= 1.5
    assert em.dt.shape == (120, 160) and em.odt.shape == (N_ORIENT, 120, 160)


def test_gray_of_rgb_and_nir():
    rgb = np.zeros((4, 4, 3), np.float32)
    rgb[..., 1] = 1.0
    assert to_gray(rgb)[0, 0] == pytest.approx(0.587, abs=1e-3)
    nir = np.full((4, 4, 1), 0.3, np.float32)
    assert to_gray(nir)[0, 0] == pytest.approx(0.3)


# ---- feature ---------------------------------------------------------------------------


def test_thresholds_follow_the_image_not_constants():
    """A dim copy of a scene gives the same edges: thresholds come from its gradients."""
    bright = _rectangle(value=0.9, bg=0.3, noise=0.01)
    dim = bright * 0.25
    e1, _, thr1 = auto_canny(bright)
    e2, _, thr2 = auto_canny(dim)
    assert thr2[1] < 0.4 * thr1[1]
    assert (e1 & e2).sum() >= 0.9 * max(e1.sum(), e2.sum())


def test_noise_alone_gives_few_edges():
    flat = np.clip(np.random.default_rng(1).normal(0.5, 0.02, (120, 160, 3)), 0, 1).astype(np.float32)
    e, _, _ = auto_canny(flat)
    assert e.mean() < 0.03


def test_distance_transform_values_and_truncation():
    edges = np.zeros((50, 60), bool)
    edges[:, 10] = True
    dt = distance_transform(edges)
    assert dt[5, 10] == 0 and dt[5, 13] == pytest.approx(3, abs=1e-3) and dt[5, 40] == pytest.approx(30, abs=1e-3)
    dtt = distance_transform(edges, truncate=10)
    assert dtt.max() == pytest.approx(10)
    assert distance_transform(np.zeros((5, 5), bool), truncate=7).max() == 7


def test_orientation_bins_and_oriented_distance():
    # Worked number of the module docstring: 100 deg falls in bin 3 of 6.
    assert orientation_bin(100.0) == 3 and orientation_bin(0.0) == 0 and orientation_bin(179.9) == N_ORIENT - 1
    assert orientation_bin(-10.0) == orientation_bin(170.0)
    em = edge_map(_rectangle())
    top = em.orient_bin[38:42, 60:100][em.edges[38:42, 60:100]]
    assert len(top) > 30 and set(np.unique(top)) <= {0, N_ORIENT - 1}
    left = em.orient_bin[45:75, 49:51][em.edges[45:75, 49:51]]
    assert np.all(left == orientation_bin(90.0))
    # A horizontal model edge just below the top side is near in bin 0; a vertical model
    # edge in the middle of that side finds no vertical image edge nearby.
    assert em.odt[0, 42, 80] <= 3
    assert em.odt[orientation_bin(90.0), 41, 80] >= 20
