"""SH lighting (Eqs. 1.6-1.7): recovered shading over the visible normals vs the truth."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from engine.core.camera import Intrinsics, look_at
from engine.core.mesh import LabeledMesh, Template
from engine.core.sh import direction_from_angles, sh_basis, sh_from_light, shading
from engine.photometry.lighting import estimate_lighting, harmonic_images, light_part, plausible
from engine.photometry.reflectance import estimate_albedo_from_render
from engine.render.renderer import get_renderer
from engine.sim.synth import render_image
from engine.templates.registry import get_template

K = Intrinsics.default(320, 240)


def _sphere_template() -> Template:
    s = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
    V = np.asarray(s.vertices) + [0, 0, 1.0]
    m = LabeledMesh("test:sphere", V, np.asarray(s.faces), np.zeros(len(s.faces), np.int8), crease_angle_deg=80)
    return Template("sphere", "sphere", m, m)


def test_harmonic_images_are_albedo_times_basis():
    n = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    b = harmonic_images(n, [0.5, 0.25])
    assert b.shape == (2, 2, 9)
    assert np.allclose(b[0, 0], 0.5 * sh_basis(n[0]))
    assert np.allclose(b[1, 1], 0.25 * sh_basis(n[1]))
    # Eq. 1.7 then Eq. 1.6: the image is B @ l.
    sh = sh_from_light([0.3, -0.4, -0.8], 1.0, 0.2)
    assert np.allclose(b[:, 0] @ sh[0], 0.5 * shading(n, sh)[:, 0])


def test_coefficients_recovered_exactly_on_a_sphere():
    """Worked number: light from the camera, no ambient -> b00 = pi * Y00 = 0.886227."""
    tpl = _sphere_template()
    pose = look_at(0, 0, 6.0, target=(0, 0, 1.0))
    sh = sh_from_light([0.0, 0.0, -1.0], 1.0, 0.0)
    g = get_renderer().render(tpl.render, pose, K)
    m = g.mask
    n = g.normals[m].astype(np.float64)
    vals = 0.7 * shading(n, sh)
    l = estimate_lighting(vals, n, [0.7])
    assert l[0, 0] == pytest.approx(0.886227, rel=1e-3)
    assert np.allclose(l, sh, atol=2e-3)


@pytest.mark.parametrize(
    "model,albedo,light,ambient",
    [
        ("sedan", (0.6, 0.2, 0.1), (30, 40), 0.2),
        ("suv", (0.3, 0.5, 0.7), (120, 25), 0.1),
        ("compact", (0.8, 0.8, 0.75), (300, 60), 0.35),
        ("truck", (0.6,), (60, 45), 0.25),
        ("pickup", (0.4,), (200, 20), 0.15),
    ],
)
def test_recovered_shading_within_2_percent_rms(model, albedo, light, ambient):
    C = len(albedo)
    sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, ambient), C, axis=0)
    s = render_image(get_template(model), look_at(40, 15, 9.0), K, albedo, sh, background="clutter", noise_std=0.003)
    est, vals, basis, idx = estimate_albedo_from_render(s.image, s.gbuf)
    l = estimate_lighting(vals, basis, est.albedo, est.inliers)
    assert l.shape == (C, 9)
    n = s.gbuf.normals[s.body_mask]
    truth, got = shading(n, sh), shading(n, l)
    rms = np.sqrt(((got - truth) ** 2).mean(0)) / np.sqrt((truth**2).mean(0))
    assert np.all(rms < 0.02), rms


def test_inliers_keep_highlights_out_of_the_lighting():
    albedo = (0.5, 0.4, 0.3)
    sh = np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.2), 3, axis=0)
    s = render_image(get_template("sedan"), look_at(35, 20, 9.0), K, albedo, sh, highlight=0.8)
    est, vals, basis, idx = estimate_albedo_from_render(s.image, s.gbuf)
    robust = estimate_lighting(vals, basis, est.albedo, est.inliers)
    naive = estimate_lighting(vals, basis, est.albedo)
    n = s.gbuf.normals[s.body_mask]
    err = lambda l: np.sqrt(((shading(n, l) - shading(n, sh)) ** 2).mean())  # noqa: E731
    assert err(robust) < 0.02 * np.sqrt((shading(n, sh) ** 2).mean())
    assert err(robust) < err(naive)


# ----------------------------------------------------------------------------- guard


def test_light_part_is_exact_on_an_ambient_plus_distant_light():
    """Worked number: light_part(sh_from_light(d, 0.7, 0.2)) is that same light."""
    sh = sh_from_light([0.3, -0.5, -0.8], [0.7, 0.5], [0.2, 0.1])
    assert np.allclose(light_part(sh), sh, atol=1e-12)
    assert plausible(sh)
    bad = sh.copy()
    bad[:, 4] = -3.0  # a second-order term that makes part of the sphere negative
    assert not plausible(bad[0])
    assert plausible(light_part(bad))


def test_near_black_channel_stays_plausible():
    """A channel with albedo 0.01 under 1 % noise: plain least squares divides noise by 0.01 and
    runs away (negative light somewhere, coefficients in the tens); the guard keeps it a
    physical light and leaves the well-exposed channels as they were."""
    albedo = (0.7, 0.5, 0.01)
    sh = np.repeat(sh_from_light(direction_from_angles(300, 60), 1.0, 0.3), 3, axis=0)
    s = render_image(get_template("compact"), look_at(120, 30, 9.0), K, albedo, sh, noise_std=0.01)
    est, vals, basis, idx = estimate_albedo_from_render(s.image, s.gbuf)
    Y = basis[est.inliers]
    plain = (np.linalg.lstsq(Y, vals[est.inliers], rcond=None)[0] / np.maximum(est.albedo, 1e-4)).T
    assert not plausible(plain[2])
    l = estimate_lighting(vals, basis, est.albedo, est.inliers, prior=est.prior_sh())
    assert all(plausible(row) for row in l)
    n = s.gbuf.normals[s.body_mask]
    truth = shading(n, sh)
    rms = np.sqrt(((shading(n, l) - truth) ** 2).mean(0)) / np.sqrt((truth**2).mean(0))
    assert np.all(rms[:2] < 0.02) and rms[2] < 0.25, rms
