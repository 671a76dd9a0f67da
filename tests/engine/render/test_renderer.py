"""The EGL renderer's G-buffers checked against analytic geometry of a box."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at, project
from engine.core.errors import InputError
from engine.core.mesh import PART_BODY, PART_WINDOW, LabeledMesh
from engine.render.renderer import geometric_edges, get_renderer
from engine.templates.loft import box
from engine.templates.registry import get_template

LO, HI = np.array([-2.0, -0.9, 0.0]), np.array([2.0, 0.9, 1.5])
K = Intrinsics.default(160, 120)
POSE = look_at(35, 20, 10, target=(0, 0, 0.75))


@pytest.fixture(scope="module")
def box_mesh() -> LabeledMesh:
    V, F = box(LO, HI)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    parts = np.where(n[:, 2] > 0.5, PART_WINDOW, PART_BODY).astype(np.int8)  # the top is "window"
    return LabeledMesh("renderer-test-box", V, F, parts, crease_angle_deg=35.0)


@pytest.fixture(scope="module")
def out(box_mesh):
    return get_renderer().render(box_mesh, POSE, K)


def _geometric_edges_reference(normals, depth, part, mask, crease_deg=30.0, depth_jump=0.05):
    """The original whole-frame numpy edge map: the semantics the fast version must keep."""
    H, W = mask.shape
    e = np.zeros((H, W), dtype=bool)
    cos_lim = np.cos(np.radians(crease_deg))
    for dy, dx in ((0, 1), (1, 0)):
        a = (slice(0, H - dy), slice(0, W - dx))
        b = (slice(dy, H), slice(dx, W))
        ma, mb = mask[a], mask[b]
        sil = ma != mb
        both = ma & mb
        with np.errstate(invalid="ignore"):
            dot = (normals[a] * normals[b]).sum(-1)
            rel = np.abs(depth[a] - depth[b]) / np.minimum(depth[a], depth[b])
        inner = both & ((part[a] != part[b]) | (dot < cos_lim) | (rel > depth_jump))
        hit = sil | inner
        # Mark the vehicle-side pixel of a silhouette pair and both pixels of an inner edge.
        e[a] |= hit & ma
        e[b] |= hit & mb
    return e


def _both(g, **kw):
    """(fast, reference) edge maps of one RenderOutput's buffers."""
    args = (g.normals, g.depth, g.part, g.mask)
    return geometric_edges(*args, **kw), _geometric_edges_reference(*args, **kw)


def _pixel_rays(K, pose, vs, us):
    """Vehicle-frame ray origins and directions through pixel centres (u, v)."""
    d_cam = np.stack([(us - K.cx) / K.fx, (vs - K.cy) / K.fy, np.ones_like(us, dtype=float)], -1)
    return pose.camera_center, d_cam @ pose.R  # R.T @ d for each row


# ---- smoke / facts -------------------------------------------------------------------------


def test_dtypes_shapes_and_background_values(out):
    H, W = K.height, K.width
    assert out.normals.shape == (H, W, 3) and out.normals.dtype == np.float32
    assert out.depth.shape == (H, W) and out.depth.dtype == np.float32
    assert out.part.dtype == np.int8 and out.tri.dtype == np.int32 and out.mask.dtype == bool
    bg = ~out.mask
    assert bg.any() and out.mask.any()
    assert np.isinf(out.depth[bg]).all() and (out.part[bg] == -1).all() and (out.tri[bg] == -1).all()
    assert (out.normals[bg] == 0).all()
    assert np.isfinite(out.depth[out.mask]).all()


def test_gl_renderer_string():
    assert isinstance(get_renderer().gl_renderer, str) and get_renderer().gl_renderer != "unknown"


def test_bad_size_raises(box_mesh):
    with pytest.raises(ValueError):
        get_renderer().render(box_mesh, POSE, Intrinsics.default(0, 10))


# ---- feature: geometry ---------------------------------------------------------------------


def test_face_normals_are_R_times_world_normals(out, box_mesh):
    fn = box_mesh.face_normals
    tri = out.tri[out.mask]
    want = fn[tri] @ POSE.R.T
    got = out.normals[out.mask]
    assert np.allclose(got, want, atol=2e-3)
    # The three faces seen from az 35 / el 20 are front (+x), left (+y) and top (+z).
    seen = {tuple(np.round(n).astype(int)) for n in fn[np.unique(tri)]}
    assert seen == {(1, 0, 0), (0, 1, 0), (0, 0, 1)}


def test_depth_is_camera_z_of_the_surface_point(out, box_mesh):
    vs, us = np.nonzero(out.mask)
    C, d = _pixel_rays(K, POSE, vs.astype(float), us.astype(float))
    n = box_mesh.face_normals[out.tri[vs, us]]
    # Each visible face lies on a plane n . X = n . HI (the box's max corner is on +x, +y, +z).
    plane = (n * HI).sum(1)
    s = (plane - n @ C) / (n * d).sum(1)
    X = C + s[:, None] * d
    assert np.all(X >= LO - 1e-3) and np.all(X <= HI + 1e-3)
    z = POSE.transform(X)[:, 2]
    assert np.allclose(out.depth[vs, us], z, rtol=1e-4)


def test_part_and_triangle_ids(out, box_mesh):
    tri = out.tri[out.mask]
    assert (tri >= 0).all() and (tri < box_mesh.n_triangles).all()
    assert np.array_equal(out.part[out.mask], box_mesh.face_parts[tri])
    # The top shows as the "window" part, and both of its triangles are hit.
    top = np.flatnonzero(box_mesh.face_normals[:, 2] > 0.5)
    assert set(np.unique(tri[out.part[out.mask] == PART_WINDOW])) == set(top)
    # A pixel's triangle contains the surface point the pixel sees (barycentric test).
    vs, us = np.nonzero(out.mask)
    C, d = _pixel_rays(K, POSE, vs.astype(float), us.astype(float))
    t_ids = out.tri[vs, us]
    v = box_mesh.vertices[box_mesh.faces[t_ids]]
    X = C + (out.depth[vs, us] / (d @ POSE.R.T)[:, 2])[:, None] * d
    e0, e1, ep = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0], X - v[:, 0]
    d00, d01, d11 = (e0 * e0).sum(1), (e0 * e1).sum(1), (e1 * e1).sum(1)
    d20, d21 = (ep * e0).sum(1), (ep * e1).sum(1)
    den = d00 * d11 - d01 * d01
    b1 = (d11 * d20 - d01 * d21) / den
    b2 = (d00 * d21 - d01 * d20) / den
    inside = (b1 > -0.02) & (b2 > -0.02) & (b1 + b2 < 1.02)
    assert inside.mean() > 0.99


def test_mask_bbox_equals_projected_bbox(out, box_mesh):
    uv, _ = project(box_mesh.vertices, POSE, K)
    x, y, w, h = out.bbox
    assert abs(x - uv[:, 0].min()) <= 1.5 and abs(x + w - 1 - uv[:, 0].max()) <= 1.5
    assert abs(y - uv[:, 1].min()) <= 1.5 and abs(y + h - 1 - uv[:, 1].max()) <= 1.5


def test_edges_include_the_silhouette_and_the_creases(out):
    m = out.mask
    inner = m.copy()
    inner[1:] &= m[:-1]
    inner[:-1] &= m[1:]
    inner[:, 1:] &= m[:, :-1]
    inner[:, :-1] &= m[:, 1:]
    boundary = m & ~inner
    assert out.edges[boundary].all()
    assert not out.edges[~m].any()
    # The box's visible creases add edge pixels well inside the silhouette.
    assert (out.edges & inner).sum() > 0.5 * boundary.sum()
    # The same function on the raw buffers gives the same map.
    assert np.array_equal(out.edges, geometric_edges(out.normals, out.depth, out.part, out.mask))


# Real template renders: whole vehicle, close-ups cut by the image border, a rolled camera.
TEMPLATE_VIEWS = [
    ("sedan", dict(azimuth_deg=30, elevation_deg=15, distance_m=2.2)),
    ("truck", dict(azimuth_deg=200, elevation_deg=35, distance_m=2.2, roll_deg=20)),
    ("compact", dict(azimuth_deg=90, elevation_deg=5, distance_m=0.8)),
    ("pickup", dict(azimuth_deg=315, elevation_deg=25, distance_m=1.0)),
]


@pytest.mark.parametrize("template_id,view", TEMPLATE_VIEWS, ids=[t for t, _ in TEMPLATE_VIEWS])
def test_fast_edges_equal_the_reference_on_template_renders(template_id, view):
    t = get_template(template_id)
    L, _, H = t.dimensions_m
    view = dict(view, distance_m=view["distance_m"] * max(L, H))
    g = get_renderer().render(t.render, look_at(target=(0, 0, H / 2), **view), Intrinsics.default(320, 240))
    fast, ref = _both(g)
    assert ref.sum() > 500  # a real edge map, not an empty one
    # Bit-identical: same float32 products/sums in the same order, same float32 thresholds.
    assert np.array_equal(fast, ref), f"{(fast != ref).sum()} of {ref.sum()} edge pixels differ"
    assert np.array_equal(g.edges, ref)
    # Other thresholds move the crease and depth tests the same way in both.
    fast, ref = _both(g, crease_deg=12.0, depth_jump=0.01)
    assert np.array_equal(fast, ref) and ref.sum() > g.edges.sum()


def test_close_up_touching_the_border_has_no_border_silhouette():
    t = get_template("compact")
    g = get_renderer().render(
        t.render, look_at(90, 5, 0.8 * t.dimensions_m[0], target=(0, 0, 0.7)), Intrinsics.default(160, 120)
    )
    x, y, w, h = g.bbox
    assert x == 0 and x + w == 160  # the vehicle is cut by both side borders
    e = g.edges
    # Border pixels are edges only where the geometry says so, as in the reference.
    assert not e[:, 0][g.mask[:, 0]].all()
    assert np.array_equal(e, _both(g)[1])


def _pair_edges(n_left, n_right, z_left=4.0, z_right=4.0):
    """(fast, reference) edge flags of a 1x2 all-vehicle image of one part."""
    normals = np.array([[n_left, n_right]], np.float32)
    depth = np.array([[z_left, z_right]], np.float32)
    part, mask = np.zeros((1, 2), np.int8), np.ones((1, 2), bool)
    return (
        geometric_edges(normals, depth, part, mask).tolist(),
        _geometric_edges_reference(normals, depth, part, mask).tolist(),
    )


def test_edges_at_the_exact_crease_and_depth_thresholds():
    # The dot product and the relative depth jump land on the float32 numbers just around the
    # thresholds, where a float32-rounded cos 30 deg or a multiply-instead-of-divide would err.
    below = np.float32(np.cos(np.radians(30.0)))  # 0.8660254 < cos 30 deg (float64): a crease
    above = np.nextafter(below, np.float32(1))  # 0.86602545 > cos 30 deg: no crease
    x = (1, 0, 0)
    assert _pair_edges(x, (below, 0.5, 0)) == ([[True, True]],) * 2
    assert _pair_edges(x, (above, 0.5, 0)) == ([[False, False]],) * 2
    # 1 + k 2^-23 is exact in float32, so the relative jump is k 2^-23 exactly.
    ulp = np.float32(2.0**-23)
    k = int(np.float32(0.05) / ulp)
    for step in (k, k + 1):
        jump = np.float32(step * ulp)
        want = bool(jump > np.float32(0.05))
        assert _pair_edges(x, x, 1.0, np.float32(1) + jump) == ([[want, want]],) * 2
    assert _pair_edges(x, x, 1.0, np.float32(1) + np.float32(k * ulp)) != _pair_edges(
        x, x, 1.0, np.float32(1) + np.float32((k + 1) * ulp)
    )


@pytest.mark.parametrize("shape", [(1, 1), (1, 7), (6, 1), (2, 2), (37, 53), (150, 5)])  # 150 rows: 3 bands
def test_random_buffers_small_and_border_shapes_equal_the_reference(shape):
    rng = np.random.default_rng(sum(shape))
    for _ in range(5):
        mask = rng.random(shape) < rng.uniform(0.2, 0.9)
        normals = rng.normal(size=shape + (3,)).astype(np.float32)
        normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
        normals[~mask] = 0
        depth = rng.uniform(3.0, 3.4, shape).astype(np.float32)
        depth[~mask] = np.inf
        part = np.where(mask, rng.integers(0, 2, shape), -1).astype(np.int8)
        for kw in ({}, dict(crease_deg=120.0, depth_jump=0.2)):
            ref = _geometric_edges_reference(normals, depth, part, mask, **kw)
            assert np.array_equal(geometric_edges(normals, depth, part, mask, **kw), ref)


def test_no_vehicle_gives_no_edges():
    H, W = 5, 6
    e = geometric_edges(
        np.zeros((H, W, 3), np.float32),
        np.full((H, W), np.inf, np.float32),
        np.full((H, W), -1, np.int8),
        np.zeros((H, W), bool),
    )
    assert e.shape == (H, W) and e.dtype == bool and not e.any()


def test_mismatched_buffer_shapes_raise_input_error(out):
    with pytest.raises(InputError):
        geometric_edges(out.normals, out.depth[:-1], out.part, out.mask)
    with pytest.raises(InputError):
        geometric_edges(out.normals[..., :2], out.depth, out.part, out.mask)


def test_nothing_visible_gives_no_bbox(box_mesh):
    g = get_renderer().render(box_mesh, look_at(0, 0, 10), Intrinsics(100, 100, 5000, 50, 64, 48))
    assert g.bbox is None and not g.mask.any()


def test_mesh_cache_follows_geometry(box_mesh):
    # A new mesh with the same key but other geometry replaces the cached buffers.
    V, F = box(LO * 0.5, HI * 0.5)
    small = LabeledMesh(box_mesh.key, V, F, np.zeros(len(F), np.int8))
    r = get_renderer()
    a = r.render(box_mesh, POSE, K).mask.sum()
    b = r.render(small, POSE, K).mask.sum()
    assert b < 0.5 * a
    assert r.render(box_mesh, POSE, K).mask.sum() == a


# ---- concurrency ---------------------------------------------------------------------------


def test_two_threads_render_concurrently(box_mesh):
    r = get_renderer()
    poses = [look_at(az, 15, 10, target=(0, 0, 0.75)) for az in range(0, 360, 30)]
    want = [r.render(box_mesh, p, K).mask.copy() for p in poses]

    def job(i):
        return i, r.render(box_mesh, poses[i], K).mask.copy()

    with ThreadPoolExecutor(max_workers=2) as ex:
        got = list(ex.map(job, list(range(len(poses))) * 2))
    for i, m in got:
        assert np.array_equal(m, want[i])
