"""Synthetic images: the contract's image model exactly, round trips, and the realism options."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL, PART_WINDOW
from engine.core.sh import direction_from_angles, sh_basis, sh_from_light
from engine.sim.synth import BACKGROUNDS, PART_ALBEDO, make_background, render_image
from engine.templates.registry import get_template

K = Intrinsics.default(240, 180)


@pytest.fixture(scope="module")
def sedan():
    return get_template("sedan")


@pytest.fixture(scope="module")
def pose(sedan):
    return look_at(35, 15, 11, target=(0, 0, sedan.dimensions_m[2] / 2))


@pytest.fixture(scope="module")
def sh3():
    return np.repeat(sh_from_light(direction_from_angles(120, 45), 0.8, 0.3), 3, axis=0)


# ---- feature: image formation ----------------------------------------------------------------


def test_pixels_follow_albedo_times_sh_shading(sedan, pose, sh3):
    albedo = np.array([0.6, 0.1, 0.3])
    s = render_image(sedan, pose, K, albedo, sh3)
    g = s.gbuf
    n = g.normals[g.mask]
    shade = sh_basis(n) @ sh3.T
    rho = np.where((g.part[g.mask] == PART_BODY)[:, None], albedo[None, :], 0.0)
    for pid, a in PART_ALBEDO.items():
        rho[g.part[g.mask] == pid] = a
    want = np.clip(rho * shade, 0, 1)
    assert np.allclose(s.image[g.mask], want, atol=1e-5)
    assert (s.image[~g.mask] == 0).all()  # black background


def test_albedo_and_lighting_round_trip(sedan, pose):
    # Known albedo and SH -> image -> least squares over body pixels recovers both.
    albedo = np.array([0.55, 0.25, 0.15])
    sh = np.repeat(sh_from_light(direction_from_angles(60, 40), 0.7, 0.25), 3, axis=0)
    s = render_image(sedan, pose, K, albedo, sh)
    body = s.body_mask
    B = sh_basis(s.gbuf.normals[body])
    I = s.image[body]
    # With the albedo known, lighting comes back by linear least squares (Eq. 1.6).
    for c in range(3):
        est, *_ = np.linalg.lstsq(albedo[c] * B, I[:, c], rcond=None)
        assert np.allclose(B @ est, B @ sh[c], atol=2e-3)
    # With the lighting known, albedo is the ratio of image to shading (Eqs. 1.3-1.5).
    shade = B @ sh.T
    est_albedo = (I * shade).sum(0) / (shade * shade).sum(0)
    assert np.allclose(est_albedo, albedo, atol=1e-3)


def test_every_part_has_its_material(sedan, sh3):
    s = render_image(sedan, look_at(10, 10, 9, target=(0, 0, 0.7)), K, [0.6, 0.1, 0.1], sh3)
    parts = set(np.unique(s.gbuf.part[s.gbuf.mask]).tolist())
    assert {PART_BODY, PART_WINDOW, PART_WHEEL, PART_LIGHT} <= parts
    # Lights are the brightest pixels, wheels and windows darker than the body's red.
    img, part = s.image.mean(2), s.gbuf.part
    assert img[part == PART_LIGHT].mean() > img[part == PART_BODY].mean() > img[part == PART_WHEEL].mean()


def test_nir_is_one_channel_and_a_scalar_albedo_broadcasts(sedan, pose):
    sh = sh_from_light(direction_from_angles(90, 30), 0.9, 0.2)
    s = render_image(sedan, pose, K, 0.5, sh)
    assert s.image.shape == (180, 240, 1) and s.image.dtype == np.float32
    s3 = render_image(sedan, pose, K, 0.5, np.repeat(sh, 3, axis=0))
    assert np.allclose(s3.image[..., 0], s.image[..., 0])


def test_search_lod_renders_too(sedan, pose, sh3):
    a = render_image(sedan, pose, K, [0.5] * 3, sh3, lod="search").gbuf.mask
    b = render_image(sedan, pose, K, [0.5] * 3, sh3).gbuf.mask
    assert (a & b).sum() / (a | b).sum() > 0.9


# ---- feature: realism options ----------------------------------------------------------------


@pytest.mark.parametrize("kind", BACKGROUNDS)
def test_backgrounds(kind):
    bg = make_background(kind, 60, 80, 3, np.random.default_rng(0))
    assert bg.shape == (60, 80, 3) and bg.dtype == np.float32
    assert 0 <= bg.min() and bg.max() <= 1
    if kind == "clutter":
        assert bg.std() > 0.05


def test_clutter_is_seeded(sedan, pose, sh3):
    a = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="clutter", seed=1).image
    b = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="clutter", seed=1).image
    c = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="clutter", seed=2).image
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_noise_has_the_asked_std(sedan, pose, sh3):
    clean = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey").image
    noisy = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey", noise_std=0.03).image
    d = (noisy - clean)[~render_image(sedan, pose, K, [0.6] * 3, sh3).gbuf.mask]
    assert d.std() == pytest.approx(0.03, rel=0.05)


def test_highlight_brightens_body_pixels_and_leaves_them_out_of_body_mask(sedan, sh3):
    pose = look_at(0, 40, 9, target=(0, 0, 0.7))  # the hood faces the light and the camera
    plain = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3)
    shiny = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, highlight=0.5)
    hl = shiny.highlight_mask
    assert hl.any() and not plain.highlight_mask.any()
    assert (shiny.image[hl] > plain.image[hl] + 0.01).all()
    assert not (shiny.body_mask & hl).any()
    assert (shiny.gbuf.part[hl] == PART_BODY).all()


def test_shadow_darkens_the_ground_only(sedan, pose, sh3):
    plain = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey")
    shade = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey", shadow=True)
    m = plain.gbuf.mask
    assert np.array_equal(plain.image[m], shade.image[m])
    darker = (shade.image < plain.image - 0.05).all(axis=2)
    assert darker.sum() > 50
    ys, _ = np.nonzero(darker)
    x, y, w, h = plain.gbuf.bbox
    assert ys.mean() > y + 0.5 * h  # under the vehicle, not above it


def test_blur_softens_the_silhouette(sedan, pose, sh3):
    a = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey").image
    b = render_image(sedan, pose, K, [0.6, 0.1, 0.1], sh3, background="grey", blur_px=2.0).image

    def grad(im):
        return np.abs(np.diff(im.mean(2), axis=1)).max()

    assert grad(b) < 0.6 * grad(a)


# ---- exception -------------------------------------------------------------------------------


def test_albedo_channel_mismatch(sedan, pose, sh3):
    with pytest.raises(ValueError, match="channels"):
        render_image(sedan, pose, K, [0.5, 0.5], sh3)


def test_unknown_background(sedan, pose, sh3):
    with pytest.raises(ValueError, match="background"):
        render_image(sedan, pose, K, [0.5] * 3, sh3, background="sky")
