"""Relighting (Eq. 1.9) and NMD (Eq. 1.10): worked numbers and the per-triangle split."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.sh import direction_from_angles, sh_from_light, shading
from engine.photometry.relight import (
    MIN_COMMON_PIXELS,
    TriangleSums,
    nmd,
    nmd_from_sums,
    nmd_uniform_from_sums,
    relight_texels,
)
from engine.render.renderer import get_renderer
from engine.templates.registry import get_template

K = Intrinsics.default(160, 120)


def test_nmd_worked_numbers():
    b = np.ones((10, 10, 1))
    a = np.zeros((10, 10, 2))
    a[..., 0] = 1.0
    bb = np.ones((10, 10, 2))
    assert nmd(2 * b, b) == pytest.approx(0.0, abs=1e-7)
    # a = (1, 0), b = (1, 1) per pixel: sqrt(2 - 2 / sqrt(2)) = 0.765.
    assert nmd(a, bb) == pytest.approx(np.sqrt(2 - np.sqrt(2)), rel=1e-6)
    assert nmd(a, 1 - a) == pytest.approx(np.sqrt(2))


def test_nmd_ignores_scale_not_pattern():
    rng = np.random.default_rng(0)
    x = rng.random((20, 20, 3))
    y = rng.random((20, 20, 3))
    assert nmd(0.3 * x, x) < 1e-7
    assert nmd(x, y) > 0.2
    m = np.zeros((20, 20), bool)
    m[:5, :5] = True  # 25 pixels < MIN_COMMON_PIXELS
    assert MIN_COMMON_PIXELS > 25 and nmd(x, y, m) == np.inf


def test_relight_draws_texels_times_shading():
    tpl = get_template("sedan")
    g = get_renderer().render(tpl.render, look_at(30, 15, 9.0), K)
    F = tpl.render.n_triangles
    tx = np.full((F, 3), 0.5, np.float32)
    tx[::2] = np.nan
    sh = np.repeat(sh_from_light(direction_from_angles(20, 40), 1.0, 0.2), 3, axis=0)
    img = relight_texels(tx, g, sh)
    m = g.mask & (g.tri % 2 == 1)
    assert np.allclose(img[m], 0.5 * shading(g.normals[m], sh), atol=1e-5)
    assert np.isnan(img[g.mask & (g.tri % 2 == 0)]).all() and np.isnan(img[~g.mask]).all()
    flat = relight_texels(tx, g, None)
    assert np.allclose(flat[m], 0.5)


def test_sums_reproduce_the_image_nmd_for_many_references():
    tpl = get_template("suv")
    g = get_renderer().render(tpl.render, look_at(60, 20, 9.0), K)
    F = tpl.render.n_triangles
    sh = np.repeat(sh_from_light(direction_from_angles(120, 30), 1.0, 0.2), 3, axis=0)
    rng = np.random.default_rng(1)
    target = np.clip(rng.random((K.height, K.width, 3)) * 0.6, 0, 1)
    valid = g.mask & (rng.random(g.mask.shape) > 0.2)
    sums = TriangleSums.build(target, g, sh, valid)
    refs = rng.random((5, F, 3)).astype(np.float32)
    refs[1, rng.random(F) < 0.5] = np.nan
    got = nmd_from_sums(sums, refs[:, sums.tris])
    for r in range(5):
        relit = relight_texels(refs[r], g, sh)
        assert got[r] == pytest.approx(nmd(relit, target, valid), rel=1e-6)
    # Uniform albedo: the same as a texel map that holds one colour everywhere.
    rho = np.array([[0.5, 0.2, 0.1], [0.1, 0.2, 0.5]])
    uni = nmd_uniform_from_sums(sums, np.ones(len(sums.tris), bool), rho)
    for r in range(2):
        assert uni[r] == pytest.approx(nmd(relight_texels(np.tile(rho[r], (F, 1)), g, sh), target, valid), rel=1e-6)
