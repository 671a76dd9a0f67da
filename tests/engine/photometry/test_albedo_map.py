"""Per-texel albedo map: uniform and two-tone round trips, unseen texels, mirror map."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.mesh import PART_BODY, PART_WINDOW, LabeledMesh
from engine.core.sh import direction_from_angles, sh_from_light
from engine.photometry.albedo_map import (
    TexelMap,
    estimate_albedo_map,
    face_adjacency,
    fill_mirrored,
    group_median,
    mirror_map,
    raw_texel_colours,
    regularised_albedo,
    uniform_texels,
)
from engine.photometry.relight import relight_texels
from engine.render.renderer import get_renderer
from engine.sim.synth import PART_ALBEDO, render_image
from engine.templates.registry import get_template
from tests.engine.texels import two_tone_texels

K = Intrinsics.default(320, 240)
SH = np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.25), 3, axis=0)


def test_group_median_matches_numpy():
    rng = np.random.default_rng(3)
    keys = rng.integers(0, 50, 2000)
    vals = rng.random((2000, 2)) * 3
    med, count = group_median(keys, vals, 60)
    assert np.array_equal(count, np.bincount(keys, minlength=60))
    for k in (0, 17, 49):
        assert np.allclose(med[k], np.median(vals[keys == k], axis=0))
    assert np.isnan(med[50:]).all()


def test_uniform_car_reads_its_albedo_on_every_seen_body_texel():
    tpl = get_template("sedan")
    albedo = (0.6, 0.2, 0.1)
    s = render_image(tpl, look_at(40, 15, 9.0), K, albedo, SH, noise_std=0.003)
    tm = estimate_albedo_map(s.image, s.gbuf, SH, tpl.render.n_triangles)
    body = tpl.render.face_parts == PART_BODY
    seen = tm.known & body
    assert seen.sum() > 300
    assert np.allclose(np.median(tm.values[seen], axis=0), albedo, rtol=0.02)
    # Unseen texels are NaN with count 0, never guessed.
    assert np.isnan(tm.values[~tm.known]).all() and (tm.count[~tm.known] == 0).all()
    visible = np.unique(s.gbuf.tri[s.gbuf.mask])
    assert not tm.known[np.setdiff1d(np.arange(tpl.render.n_triangles), visible)].any()
    # Windows read their own (dark) material.
    win = tm.known & (tpl.render.face_parts == 1)
    assert np.allclose(np.median(tm.values[win], axis=0), PART_ALBEDO[1], atol=0.01)


def test_two_tone_round_trip():
    tpl = get_template("suv")
    tx = two_tone_texels(tpl)
    g = get_renderer().render(tpl.render, look_at(50, 20, 9.0), K)
    img = np.full((K.height, K.width, 3), 0.3, np.float32)
    img[g.mask] = relight_texels(tx, g, SH)[g.mask]
    tm = estimate_albedo_map(img, g, SH, tpl.render.n_triangles)
    ok = tm.known & (tm.count >= 3)
    err = np.abs(tm.values[ok] - tx[ok])
    assert np.median(err) < 0.005 and np.percentile(err, 95) < 0.05


def test_raw_texels_keep_the_shading():
    tpl = get_template("sedan")
    s = render_image(tpl, look_at(40, 15, 9.0), K, (0.6, 0.2, 0.1), SH)
    raw = raw_texel_colours(s.image, s.gbuf, tpl.render.n_triangles)
    k = np.flatnonzero(raw.known & (tpl.render.face_parts == PART_BODY))
    # Raw colours vary with the normal: their spread is far above the albedo map's.
    tm = estimate_albedo_map(s.image, s.gbuf, SH, tpl.render.n_triangles)
    both = k[tm.known[k]]
    assert raw.values[both, 0].std() > 5 * tm.values[both, 0].std()


def test_mirror_map_and_fill():
    tpl = get_template("compact")
    mm = mirror_map(tpl.render)
    assert mm.shape == (tpl.render.n_triangles,)
    cen = tpl.render.vertices[tpl.render.faces].mean(1)
    # A left-side triangle maps to the right side, back again (near-)exactly.
    left = np.flatnonzero(cen[:, 1] > 0.3)
    assert (cen[mm[left], 1] < 0).all()
    assert np.mean(mm[mm[left]] == left) > 0.9
    vals = np.full((len(mm), 1), np.nan, np.float32)
    count = np.zeros(len(mm), np.int32)
    vals[left] = 0.5
    count[left] = 4
    filled = fill_mirrored(TexelMap(vals, count), mm)
    assert np.allclose(filled.values[mm[left]], 0.5)
    assert (filled.count[mm[left]] == -4).all()


def test_uniform_texels_cover_the_body_only():
    tpl = get_template("pickup")
    t = uniform_texels([0.3, 0.4, 0.5], tpl.render.face_parts)
    body = tpl.render.face_parts == PART_BODY
    assert np.allclose(t[body], [0.3, 0.4, 0.5]) and np.isnan(t[~body]).all()


@pytest.mark.parametrize("floor", [0.1, 0.4])
def test_shading_floor_leaves_dark_pixels_out(floor):
    tpl = get_template("sedan")
    sh = np.repeat(sh_from_light(direction_from_angles(180, 10), 1.0, 0.02), 3, axis=0)
    s = render_image(tpl, look_at(40, 15, 9.0), K, (0.5, 0.5, 0.5), sh)
    lo = estimate_albedo_map(s.image, s.gbuf, sh, tpl.render.n_triangles, floor_fraction=floor)
    assert lo.count.sum() < s.gbuf.mask.sum()
    seen = lo.known & (tpl.render.face_parts == PART_BODY)
    assert np.allclose(np.median(lo.values[seen], axis=0), 0.5, rtol=0.03)


# ----------------------------------------------------------------------------- regularised map


def _strip(n_quads: int = 12) -> LabeledMesh:
    """A flat strip of ``n_quads`` unit squares along x (2 triangles each), mirrored in y by
    construction (y from -0.5 to 0.5); the last two quads are a window."""
    xs = np.arange(n_quads + 1, dtype=float)
    V = np.concatenate(
        [
            np.stack([xs, -0.5 * np.ones_like(xs), np.zeros_like(xs)], 1),
            np.stack([xs, 0.5 * np.ones_like(xs), np.zeros_like(xs)], 1),
        ]
    )
    top = n_quads + 1
    F = []
    for i in range(n_quads):
        F += [(i, i + 1, top + i + 1), (i, top + i + 1, top + i)]
    parts = np.zeros(len(F), np.int64)
    parts[-4:] = PART_WINDOW
    return LabeledMesh("strip-test", V, np.array(F), parts)


def test_face_adjacency_links_shared_vertices_within_a_part_only():
    m = _strip()
    A = face_adjacency(m).toarray()
    assert A.shape == (24, 24) and (A == A.T).all() and not A.diagonal().any()
    assert A[0, 1] and A[0, 2] and A[1, 3] and not A[0, 5]  # sharing a vertex; far ones not
    assert not A[18, 20] and A[20, 21]  # body triangle 18 touches window 20 but is not linked


def test_regularised_map_is_the_part_colour_plus_shrunk_smoothed_pattern():
    m = _strip()
    vals = np.full((24, 1), np.nan, np.float32)
    count = np.zeros(24, np.int32)
    vals[:10], count[:10] = 0.4, 10  # body: left half 0.4, right half 0.8, same evidence
    vals[10:20], count[10:20] = 0.8, 10
    out = regularised_albedo(TexelMap(vals, count), m, body_albedo=(0.5,), rings=1, prior=30.0)
    assert out.shape == (24, 1) and out.dtype == np.float32
    # Part colour 0.6; deep inside each half the smoothed value is the half's own, shrunk by
    # 10 / (10 + 30): 0.6 + 0.25 * (0.4 - 0.6) = 0.55 and 0.65.
    assert out[3, 0] == pytest.approx(0.55, abs=1e-6) and out[16, 0] == pytest.approx(0.65, abs=1e-6)
    assert np.isnan(out[20:]).all()  # no window pixel anywhere: left out, never guessed
    # Strong evidence keeps the pattern, none at all gives the part colour.
    sharp = regularised_albedo(TexelMap(vals, count * 1000), m, rings=1, prior=30.0)
    assert sharp[3, 0] == pytest.approx(0.4, abs=2e-3)
    flat = regularised_albedo(TexelMap(vals, count), m, rings=1, prior=1e12)
    assert np.allclose(flat[:20, 0], 0.6)
    # A body nobody saw takes the uniform albedo when one is given.
    blind = regularised_albedo(TexelMap(np.full((24, 1), np.nan, np.float32), np.zeros(24, np.int32)), m, (0.5,))
    assert np.allclose(blind[:20], 0.5) and np.isnan(blind[20:]).all()


def test_regularised_map_fills_the_unseen_side_from_the_mirror_and_keeps_two_tones():
    """A two-tone sedan seen from its left: the right side (never seen) reads as the left,
    and the white upper body stays whiter than the red lower body: a little at the default
    shrinkage (texels of 1-4 pixels at 320x240; measured 0.044 in green), almost fully with
    a weak prior (measured 0.45)."""
    tpl = get_template("sedan")
    tx = two_tone_texels(tpl)
    g = get_renderer().render(tpl.render, look_at(90, 15, 9.0), K)
    img = relight_texels(tx, g, SH)
    img[~g.mask] = 0.0
    tm = estimate_albedo_map(img, g, SH, tpl.render.n_triangles)
    reg = regularised_albedo(tm, tpl.render, (0.6, 0.15, 0.1))
    m = tpl.render
    cen = m.vertices[m.faces].mean(1)
    body = m.face_parts == PART_BODY
    right_unseen = body & (cen[:, 1] < -0.3) & (tm.count == 0)
    assert right_unseen.sum() > 1000 and np.isfinite(reg[right_unseen]).all()
    upper = tx[:, 1] > 0.5

    def contrast(r):
        return np.median(r[right_unseen & upper][:, 1]) - np.median(r[right_unseen & ~upper][:, 1])

    assert contrast(reg) > 0.03
    assert contrast(regularised_albedo(tm, tpl.render, (0.6, 0.15, 0.1), prior=0.3)) > 0.4
    # No shrinkage: the mirrored side is the painted one, but for smoothing across the seam.
    err = np.abs(regularised_albedo(tm, tpl.render, prior=0.0)[right_unseen] - tx[right_unseen]).max(1)
    assert np.mean(err < 0.01) > 0.6 and np.median(err) < 0.005  # measured 0.73 and 0.0
