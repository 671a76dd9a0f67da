"""The detail cue (engine.evidence.detail): per-cell edges and reflectance on the template surface.

Synthetic shots: the sedan template drawn with a per-face texture (a body paint with dark
trim bands and patches placed in the vehicle frame), at known poses, fitted at the true pose.
Two shots of one texture at two poses must be closer than two textures of one paint at one
pose, and a change of the light's strength must change nothing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import InputError
from engine.core.sh import sh_from_light, shading
from engine.evidence.detail import (
    FEATURES,
    GRID,
    MIN_COMMON,
    MIN_PIXELS,
    N_CELLS,
    DetailDescriptor,
    DetailView,
    cell_of_faces,
    detail_distance,
    detail_of,
    view_distance,
)
from engine.matching.fit import fit_image
from engine.render.renderer import get_renderer
from engine.templates.registry import get_template

K = Intrinsics(420.0, 420.0, 159.5, 119.5, 320, 240)
PAINT = np.array([0.55, 0.12, 0.10])


def _texture(kind: str) -> np.ndarray:
    """Per-face albedo (F, 3) of the sedan: one paint, dark details placed by ``kind``."""
    mesh = get_template("sedan").render
    c = mesh.vertices[mesh.faces].mean(axis=1)
    alb = np.tile(PAINT, (mesh.n_triangles, 1))
    if kind == "a":  # a trim band low on the sides and two dark patches near the ends
        dark = (np.abs(c[:, 2] - 0.45) < 0.06) | ((np.abs(np.abs(c[:, 0]) - 1.6) < 0.25) & (c[:, 2] > 0.6))
    else:  # stripes up the doors and a high band
        dark = (np.abs(np.sin(3.0 * c[:, 0])) > 0.85) & (c[:, 2] < 0.9) | (np.abs(c[:, 2] - 0.8) < 0.05)
    alb[dark] = 0.05
    return alb


def _shot(kind: str, azimuth: float, light: float = 1.0):
    tpl = get_template("sedan")
    pose = look_at(azimuth_deg=azimuth, elevation_deg=12.0, distance_m=9.5)
    g = get_renderer().render(tpl.render, pose, K)
    sh = np.stack([sh_from_light(np.array([0.3, -0.4, 0.85]), light, 0.4 * light)] * 3)
    img = np.full((K.height, K.width, 3), 0.35, np.float32)
    m = g.tri >= 0
    img[m] = np.clip(_texture(kind)[g.tri[m]] * shading(g.normals[m], sh), 0, 1)
    return fit_image(img, "visible", intrinsics=K, model="sedan", pose=pose)


@pytest.fixture(scope="module")
def shots():
    return {
        "a60": _shot("a", 60.0),
        "a75": _shot("a", 75.0),
        "b60": _shot("b", 60.0),
        "b75": _shot("b", 75.0),
        "a60_dim": _shot("a", 60.0, light=0.45),
    }


# --------------------------------------------------------------------------- smoke


def test_smoke_detail_of_a_fit(shots):
    d = detail_of(shots["a60"])
    assert isinstance(d, DetailDescriptor)
    assert detail_of(shots["a60"]) is d  # memoised in the fit's cache
    assert d.own == "sedan" and list(d.views) == ["sedan"]  # no template views: the own template
    assert d.cells_seen >= MIN_COMMON and d.ms > 0


def test_smoke_worked_number_of_view_distance():
    cells = np.arange(MIN_COMMON) * 7
    fa = np.zeros((MIN_COMMON, len(FEATURES)))
    fb = fa.copy()
    fb[: MIN_COMMON // 2, 2] = 0.3  # the level feature: half the cells differ by 0.3, half by -0.1
    fb[MIN_COMMON // 2 :, 2] = -0.1
    px = np.full(MIN_COMMON, 16.0)
    d, w = view_distance(DetailView("sedan", cells, fa, px), DetailView("sedan", cells, fb, px), [2])
    assert d == pytest.approx(0.4)  # the docstring's worked number: centred +-0.2, / 0.5
    assert w == pytest.approx(4.0 * MIN_COMMON)
    # A view that shares only some cells compares over those: one cell fewer is still enough.
    more = DetailView("sedan", np.r_[cells[1:], 999], np.r_[fb[1:], fb[:1]], np.r_[px[1:], 16.0])
    assert math.isfinite(
        view_distance(DetailView("sedan", np.r_[cells, 999], np.r_[fa, fa[:1]], np.r_[px, 16.0]), more)[0]
    )


# --------------------------------------------------------------------------- feature


def test_feature_same_texture_at_two_poses_closer_than_two_textures(shots):
    D = {k: detail_of(v) for k, v in shots.items()}
    same_a = detail_distance(D["a60"], D["a75"])
    same_b = detail_distance(D["b60"], D["b75"])
    for other in (detail_distance(D["a60"], D["b60"]), detail_distance(D["a75"], D["b75"])):
        assert max(same_a, same_b) < other
    assert detail_distance(D["a60"], D["b75"]) > same_a


def test_feature_light_strength_changes_nothing(shots):
    a, dim = detail_of(shots["a60"]), detail_of(shots["a60_dim"])
    other = detail_distance(a, detail_of(shots["b60"]))
    assert detail_distance(a, dim) < 0.05 * other
    assert detail_distance(a, a) == 0.0
    assert detail_distance(a, dim) == pytest.approx(detail_distance(dim, a))


def test_feature_left_and_right_fold_onto_one_cell():
    mesh = get_template("sedan").render
    cell, axes = cell_of_faces(mesh)
    c = mesh.vertices[mesh.faces].mean(axis=1)
    side = np.abs(mesh.face_normals[:, 1]) > 0.95
    left, right = side & (c[:, 1] > 0), side & (c[:, 1] < 0)
    assert left.any() and right.any()
    assert set(cell[left]) & set(cell[right])
    # The surface axes lie in the face plane and are orthonormal.
    n = mesh.face_normals
    assert np.allclose(np.einsum("fi,fik->fk", n, axes), 0.0, atol=1e-6)
    assert np.allclose(np.einsum("fik,fik->fk", axes, axes), 1.0, atol=1e-6)


# --------------------------------------------------------------------------- exception


def test_exception_detail_of_needs_a_fit():
    with pytest.raises(InputError):
        detail_of(object())


def test_exception_distance_nan_when_too_little_is_seen_by_both(shots):
    a = detail_of(shots["a60"])
    empty = DetailView("sedan", np.zeros(0, np.int64), np.zeros((0, len(FEATURES))), np.zeros(0))
    blind = DetailDescriptor({"sedan": empty}, "sedan")
    assert math.isnan(detail_distance(a, blind))
    assert view_distance(a.main, empty) == (pytest.approx(math.nan, nan_ok=True), 0.0)


# --------------------------------------------------------------------------- cardinality


def test_cardinality_cells_and_features(shots):
    mesh = get_template("sedan").render
    cell, axes = cell_of_faces(mesh)
    assert cell.shape == (mesh.n_triangles,) and axes.shape == (mesh.n_triangles, 3, 2)
    assert cell.min() >= 0 and cell.max() < N_CELLS == GRID[0] * GRID[1] * GRID[2] * 5
    v = detail_of(shots["a60"]).main
    n = v.seen
    assert v.cells.shape == (n,) and v.features.shape == (n, len(FEATURES)) and v.pixels.shape == (n,)
    assert np.all(np.diff(v.cells) > 0) and v.cells.max() < N_CELLS  # increasing cell ids
    assert np.isfinite(v.features).all() and (v.pixels >= MIN_PIXELS).all()


def test_cardinality_one_channel_nir_fit():
    tpl = get_template("sedan")
    pose = look_at(azimuth_deg=60.0, elevation_deg=12.0, distance_m=9.5)
    g = get_renderer().render(tpl.render, pose, K)
    sh = sh_from_light(np.array([0.3, -0.4, 0.85]), 1.0, 0.4).reshape(1, 9)
    img = np.full((K.height, K.width, 1), 0.35, np.float32)
    m = g.tri >= 0
    img[m] = np.clip(_texture("a")[g.tri[m], :1] * shading(g.normals[m], sh), 0, 1)
    d = detail_of(fit_image(img, "nir", intrinsics=K, model="sedan", pose=pose))
    assert d.cells_seen >= MIN_COMMON and d.main.features.shape[1] == len(FEATURES)
    assert np.isfinite(d.main.features).all()
