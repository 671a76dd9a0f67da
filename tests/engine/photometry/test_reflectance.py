"""Uniform albedo (Eqs. 1.3-1.5): round trips on synthetic renders of the real templates."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import InputError
from engine.core.sh import direction_from_angles, sh_from_light, shading
from engine.photometry.light_model import FIRST_ORDER_TO_RHO_S, kernel, rho_s_from_coeffs
from engine.photometry.lighting import estimate_lighting
from engine.photometry.paint_tones import dominant_tone
from engine.photometry.reflectance import AlbedoSettings, body_samples, estimate_albedo, estimate_albedo_from_render
from engine.render.renderer import get_renderer
from engine.sim.synth import render_image
from engine.templates.registry import get_template

K = Intrinsics.default(320, 240)


def _render(model, az, el, albedo, light, ambient=0.2, intensity=1.0, **kw):
    C = len(albedo)
    sh = np.repeat(sh_from_light(direction_from_angles(*light), intensity, ambient), C, axis=0)
    return render_image(get_template(model), look_at(az, el, 9.0), K, albedo, sh, **kw), sh


# ----------------------------------------------------------------------------- smoke


def test_kernel_is_the_sh_of_a_unit_light():
    """g(x) equals shading of sh_from_light(s, 1, 0) at cosine x (worked number g(1) = 1.0625)."""
    s = np.array([0.0, 0.0, -1.0])
    x = np.linspace(-1, 1, 9)
    n = np.stack([np.sqrt(1 - x**2), np.zeros_like(x), -x], axis=1)
    assert np.allclose(kernel(x), shading(n, sh_from_light(s))[:, 0], atol=1e-9)
    assert kernel(np.array(1.0)) == pytest.approx(1.0625)


def test_first_order_block_gives_rho_s():
    d = np.array([0.6, -0.48, -0.64])
    c = 0.7 * sh_from_light(d, 1.0, 0.3)
    assert FIRST_ORDER_TO_RHO_S == pytest.approx(0.977205, abs=1e-6)
    assert np.allclose(rho_s_from_coeffs(c)[0], 0.7 * d / np.linalg.norm(d))


# ----------------------------------------------------------------------------- feature


@pytest.mark.parametrize(
    "model,az,el,albedo,light,ambient",
    [
        ("sedan", 40, 15, (0.6, 0.2, 0.1), (30, 40), 0.2),
        ("suv", 130, 20, (0.3, 0.5, 0.7), (120, 25), 0.1),
        ("compact", 300, 25, (0.8, 0.8, 0.75), (300, 60), 0.35),
        ("pickup", 220, 10, (0.15, 0.15, 0.2), (200, 35), 0.25),
        ("truck", 60, 15, (0.7,), (60, 45), 0.2),  # near-infrared: one channel
        ("sedan", 160, 30, (0.45,), (10, 30), 0.05),  # near-infrared, low ambient
    ],
)
def test_round_trip_albedo_within_2_percent(model, az, el, albedo, light, ambient):
    s, _ = _render(model, az, el, albedo, light, ambient, background="clutter", noise_std=0.003)
    est = estimate_albedo_from_render(s.image, s.gbuf)[0]
    assert est.albedo.shape == (len(albedo),)
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.02), (est.albedo, albedo)
    assert np.dot(est.light_dir, direction_from_angles(*light)) > 0.98


def test_intensity_folds_into_albedo():
    """|s| = 1 convention: half the light reads as half the albedo (the inherent ambiguity)."""
    s, _ = _render("sedan", 40, 15, (0.6, 0.4, 0.2), (30, 40), 0.2, intensity=0.5)
    est = estimate_albedo_from_render(s.image, s.gbuf)[0]
    assert np.allclose(est.albedo, [0.3, 0.2, 0.1], rtol=0.02)


@pytest.mark.parametrize("light,highlight", [((30, 40), 0.6), ((150, 30), 0.9), ((270, 55), 0.5)])
def test_shadows_and_highlights_keep_albedo_within_5_percent(light, highlight):
    albedo = (0.55, 0.25, 0.15)
    s, _ = _render(
        "sedan", 35, 20, albedo, light, 0.2, highlight=highlight, shadow=True, background="clutter", noise_std=0.005
    )
    assert s.highlight_mask.any()
    plain = estimate_albedo_from_render(
        s.image, s.gbuf, settings=AlbedoSettings(bright_tail=0, k_bright=1e9, k_dark=1e9)
    )[0]
    est = estimate_albedo_from_render(s.image, s.gbuf)[0]
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.05), est.albedo
    # The trimming is what holds it: highlight pixels are dropped from the inliers.
    vals, _, idx = body_samples(s.image, s.gbuf)
    hl = s.highlight_mask.reshape(-1)[idx]
    assert est.inliers[hl].mean() < 0.5
    assert np.abs(est.albedo / np.array(albedo) - 1).max() <= np.abs(plain.albedo / np.array(albedo) - 1).max() + 1e-3


def test_cast_shadow_on_the_body_is_trimmed():
    """A dark band painted over part of the body (a cast shadow) does not pull the albedo."""
    albedo = (0.5, 0.5, 0.5)
    s, _ = _render("suv", 50, 15, albedo, (40, 45), 0.2)
    img = s.image.copy()
    ys, xs = np.nonzero(s.body_mask)
    band = s.body_mask & (np.arange(img.shape[1])[None, :] < np.percentile(xs, 20))
    img[band] *= 0.4
    est = estimate_albedo_from_render(img, s.gbuf)[0]
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.05), est.albedo


def test_cast_shadow_over_40_percent_of_the_body_picks_the_sunlit_mode():
    """A shadow band over 40 % of the body's width blends into one fit (albedo +43 % before
    the bimodal check); the image-to-model ratio then splits and the bright mode is refitted."""
    albedo = (0.5, 0.5, 0.5)
    s, _ = _render("suv", 50, 15, albedo, (40, 45), 0.2)
    img = s.image.copy()
    ys, xs = np.nonzero(s.body_mask)
    band = s.body_mask & (np.arange(img.shape[1])[None, :] < np.percentile(xs, 40))
    img[band] *= 0.4
    est = estimate_albedo_from_render(img, s.gbuf)[0]
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.05), est.albedo
    vals, _, idx = body_samples(img, s.gbuf)
    assert est.inliers[band.reshape(-1)[idx]].mean() < 0.2


# ----------------------------------------------------------------------------- exception


def test_too_few_body_pixels_is_an_input_error():
    with pytest.raises(InputError, match="body pixels"):
        estimate_albedo(np.full((10, 3), 0.5), np.tile([0.0, 0.0, -1.0], (10, 1)))


# ----------------------------------------------------------------------------- hard cases


def _two_tone_sample(az, el, sun_az, sun_el, seed=0):
    """The gallery's yellow compact with a black roof (per-triangle albedo), true pose and sun."""
    import math

    from engine.sim.galleries import face_albedo, paper_vehicles, render_vehicle

    veh = next(v for v in paper_vehicles() if v.vehicle_id.startswith("v7"))
    tpl = get_template(veh.template)
    pose = look_at(az, el, 12.0)
    a, e = math.radians(sun_az), math.radians(sun_el)
    d_cam = pose.R @ np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    sh = sh_from_light(d_cam, 0.7, 0.2)
    img, _ = render_vehicle(
        tpl, face_albedo(tpl, veh, "visible"), pose, K, sh, np.random.default_rng(seed), noise_std=0.01, shadow=True
    )
    g = get_renderer().render(tpl.render, pose, K)
    return img, g, pose, np.array(veh.body_rgb) * 0.7


@pytest.mark.parametrize("az,el,sun_az,sun_el", [(40, 15, 120, 40), (230, 25, 300, 55)])
@pytest.mark.slow
def test_two_tone_body_gives_the_dominant_tone(az, el, sun_az, sun_el):
    """Yellow body, black roof: without the vehicle's up and the tone split a light from
    below explains both tones and the albedo came out several times too bright."""
    img, g, pose, truth = _two_tone_sample(az, el, sun_az, sun_el)
    est = estimate_albedo_from_render(img, g, up=pose.R[:, 2])[0]
    assert np.all(np.abs(est.albedo[:2] / truth[:2] - 1) < 0.05), (est.albedo, truth)
    assert est.light_dir @ pose.R[:, 2] > 0
    est, vals, B, _ = estimate_albedo_from_render(img, g, up=pose.R[:, 2])
    sh = estimate_lighting(vals, B, est.albedo, est.inliers, prior=est.prior_sh())
    assert np.all(sh[:, 0] > 0) and np.all(np.abs(sh) < 5), sh[:, 0]


def test_glossy_grey_reflections_do_not_split_the_body():
    """A red body that mirrors grey sky over 40 % of its pixels, as bright as the paint (the
    cycles-dev glossy cars): two chromaticity clusters, but no dark tone, so no split - the
    split picked different clusters in different views and broke the "full" matching."""
    rng = np.random.default_rng(0)
    M = 3000
    shade = rng.uniform(0.3, 1.0, M)[:, None]
    red, grey = np.array([0.7, 0.2, 0.2]), np.array([0.4, 0.4, 0.4])
    I = np.where((np.arange(M) < 0.4 * M)[:, None], grey, red) * shade + rng.normal(0, 0.005, (M, 3))
    assert dominant_tone(I).all()
    # The same body with a black roof instead of the reflections does split, on the red paint.
    black = np.array([0.04, 0.04, 0.04])
    I2 = np.where((np.arange(M) < 0.4 * M)[:, None], black, red) * shade + rng.normal(0, 0.005, (M, 3))
    tone = dominant_tone(I2)
    assert not tone[: int(0.4 * M)].any() and tone[int(0.4 * M) :].mean() > 0.5
    # A saturated red body with a white roof (chromaticities 0.6 apart) splits too, on the
    # larger red part.
    white = np.array([0.85, 0.85, 0.85])
    I3 = np.where((np.arange(M) < 0.3 * M)[:, None], white, np.array([0.62, 0.07, 0.06])) * shade
    tone = dominant_tone(I3 + rng.normal(0, 0.005, (M, 3)))
    assert not tone[: int(0.3 * M)].any() and tone[int(0.3 * M) :].mean() > 0.5


def test_black_car_keeps_its_low_albedo():
    albedo = (0.05, 0.05, 0.06)
    s, _ = _render("sedan", 40, 15, albedo, (30, 40), 0.2, background="clutter", noise_std=0.003)
    est = estimate_albedo_from_render(s.image, s.gbuf)[0]
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.05), est.albedo


def test_saturated_white_car_ignores_clipped_pixels():
    """Albedo 0.95 under a bright light clips the lit side at 1.0; clipped pixels are left out."""
    albedo = (0.95, 0.95, 0.93)
    s, _ = _render("suv", 130, 20, albedo, (120, 25), 0.3, background="clutter", noise_std=0.003)
    assert (s.image[s.body_mask] >= 0.995).any(axis=1).mean() > 0.05
    est = estimate_albedo_from_render(s.image, s.gbuf)[0]
    assert np.all(np.abs(est.albedo / np.array(albedo) - 1) < 0.03), est.albedo
