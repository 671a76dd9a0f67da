"""Built-in vehicle templates: sizes, parts, winding, frame, levels of detail, caching."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import NotFoundError
from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL, PART_WINDOW
from engine.render.renderer import get_renderer
from engine.templates.loft import signed_volume
from engine.templates.registry import CATEGORIES, builtin_templates, get_template, list_templates

# The sizes (length, width, height) in metres.
STATED_DIMS = {
    "compact": (4.0, 1.75, 1.45),
    "sedan": (4.7, 1.8, 1.45),
    "pickup": (5.3, 1.9, 1.8),
    "suv": (4.7, 1.9, 1.75),
    "truck": (7.0, 2.45, 3.3),
}


@pytest.fixture(scope="module", autouse=True)
def _no_user_templates(monkeypatch_module):
    from engine.templates import registry

    monkeypatch_module.setattr(registry, "_templates_dir", None)


@pytest.fixture(scope="module")
def monkeypatch_module():
    mp = pytest.MonkeyPatch()
    yield mp
    mp.undo()


def _both_lods():
    return [(c, lod) for c in CATEGORIES for lod in ("render", "search")]


# ---- smoke -----------------------------------------------------------------------------


def test_five_builtins_with_their_categories():
    ts = builtin_templates()
    assert [t.id for t in ts] == list(CATEGORIES)
    assert [t.category for t in ts] == list(CATEGORIES)
    assert all(t.source == "builtin" for t in ts)


def test_list_templates_is_cached():
    a, b = list_templates(), list_templates()
    assert all(x is y for x, y in zip(a, b))
    assert get_template("sedan") is a[1]


def test_describe_record():
    d = get_template("pickup").describe()
    assert d["id"] == "pickup" and d["category"] == "pickup"
    assert d["triangles"] == get_template("pickup").render.n_triangles
    assert len(d["dimensions_m"]) == 3


# ---- exception -------------------------------------------------------------------------


def test_unknown_model_is_not_found_and_names_the_known_ones():
    with pytest.raises(NotFoundError, match="sedan"):
        get_template("bus")


def test_unknown_lod_raises():
    with pytest.raises(ValueError):
        get_template("suv").mesh("medium")


# ---- cardinality -----------------------------------------------------------------------


@pytest.mark.parametrize("cid", CATEGORIES)
def test_triangle_budgets(cid):
    t = get_template(cid)
    assert t.search.n_triangles <= 2000
    assert 5000 <= t.render.n_triangles <= 25000
    assert t.render.n_triangles > 4 * t.search.n_triangles


@pytest.mark.parametrize("cid", CATEGORIES)
def test_body_triangles_are_5_to_10_cm(cid):
    # The render mesh is also the per-texel albedo resolution used by the reflectance code.
    m = get_template(cid).render
    body = m.faces[m.face_parts == PART_BODY]
    v = m.vertices[body]
    edge = np.linalg.norm(v - np.roll(v, 1, axis=1), axis=2)  # every edge of every face
    assert 0.04 <= float(np.median(edge)) <= 0.13


@pytest.mark.parametrize("cid,lod", _both_lods())
def test_all_four_parts_present(cid, lod):
    parts = set(np.unique(get_template(cid).mesh(lod).face_parts).tolist())
    assert parts == {PART_BODY, PART_WINDOW, PART_WHEEL, PART_LIGHT}


def test_mesh_keys_are_unique():
    keys = [t.mesh(lod).key for t in builtin_templates() for lod in ("render", "search")]
    assert len(set(keys)) == len(keys)


# ---- feature: geometry in the contract's frame -------------------------------------------


@pytest.mark.parametrize("cid", CATEGORIES)
def test_sizes_within_ten_percent(cid):
    got = np.array(get_template(cid).dimensions_m)
    want = np.array(STATED_DIMS[cid])
    assert np.all(np.abs(got / want - 1) < 0.10), (got, want)


@pytest.mark.parametrize("cid,lod", _both_lods())
def test_frame_ground_and_centre(cid, lod):
    V = get_template(cid).mesh(lod).vertices
    lo, hi = V.min(0), V.max(0)
    assert abs(lo[2]) < 1e-9  # stands on z = 0
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=0.01)  # centred in x and y


@pytest.mark.parametrize("cid,lod", _both_lods())
def test_outward_winding(cid, lod):
    m = get_template(cid).mesh(lod)
    assert signed_volume(m.vertices, m.faces) > 0
    # Normals point away from the centroid on average (area-weighted).
    v = m.vertices[m.faces]
    cross = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    out = v.mean(1) - m.vertices.mean(0)
    assert float((cross * out).sum()) > 0
    # Every piece (body shell, wheel, light lens, bed wall) is closed and wound outwards.
    pieces = m.trimesh.split(only_watertight=False)
    assert len(pieces) >= 5
    for piece in pieces:
        assert piece.is_watertight
        assert signed_volume(piece.vertices, piece.faces) > 0


@pytest.mark.parametrize("cid,lod", _both_lods())
def test_wheels_touch_the_ground_on_both_axles_and_sides(cid, lod):
    m = get_template(cid).mesh(lod)
    wv = m.vertices[np.unique(m.faces[m.face_parts == PART_WHEEL])]
    for sx in (1, -1):
        for sy in (1, -1):
            q = wv[(np.sign(wv[:, 0]) == sx) & (np.sign(wv[:, 1]) == sy)]
            assert len(q) and abs(q[:, 2].min()) < 1e-9


@pytest.mark.parametrize("cid", CATEGORIES)
def test_front_is_plus_x(cid):
    # Lights at both ends; the nose (front tenth) stands lower than the roof or box.
    m = get_template(cid).render
    V = m.vertices
    L = np.ptp(V[:, 0])
    nose = V[V[:, 0] > V[:, 0].max() - 0.1 * L]
    assert nose[:, 2].max() < 0.8 * V[:, 2].max()
    lights = m.vertices[np.unique(m.faces[m.face_parts == PART_LIGHT])]
    assert lights[:, 0].max() > 0.45 * L and lights[:, 0].min() < -0.45 * L


@pytest.mark.parametrize("cid", ["compact", "sedan", "suv", "pickup"])
def test_windscreen_is_raked(cid):
    m = get_template(cid).render
    win = m.face_parts == PART_WINDOW
    n = m.face_normals[win]
    screen = n[(n[:, 0] > 0.3) & (n[:, 2] > 0.3)]  # forward-up glass
    assert len(screen) > 10
    # A raked windscreen: leaning back between 40 and 75 degrees from vertical.
    lean = np.degrees(np.arctan2(np.median(screen[:, 2]), np.median(screen[:, 0])))
    assert 40 < lean < 75


def test_pickup_has_an_open_cargo_bed():
    m = get_template("pickup").render
    V = m.vertices
    # Behind the cab, at mid-width, the highest surface is the bed floor, well below the rails.
    bed = V[(V[:, 0] < -1.0) & (V[:, 0] > -2.4) & (np.abs(V[:, 1]) < 0.5)]
    rails = V[(V[:, 0] < -1.0) & (V[:, 0] > -2.4) & (np.abs(V[:, 1]) > 0.88)]
    assert bed[:, 2].max() < rails[:, 2].max() - 0.3


@pytest.mark.parametrize("cid", CATEGORIES)
def test_wheel_arches_lift_the_sill(cid):
    m = get_template(cid).render
    body = m.vertices[np.unique(m.faces[m.face_parts == PART_BODY])]
    wheels = m.vertices[np.unique(m.faces[m.face_parts == PART_WHEEL])]
    x_front_axle = float(wheels[wheels[:, 0] > 0][:, 0].mean())
    r = float(wheels[:, 2].max()) / 2
    side = body[np.abs(body[:, 1]) > 0.5 * np.abs(body[:, 1]).max()]
    over = side[np.abs(side[:, 0] - x_front_axle) < 0.05]
    assert over[:, 2].min() > 2 * r  # the body clears the tyre's top there


# ---- feature: the two levels of detail agree --------------------------------------------


@pytest.mark.parametrize("cid", CATEGORIES)
def test_search_and_render_silhouettes_agree(cid):
    t = get_template(cid)
    K = Intrinsics.default(160, 120)
    r = get_renderer()
    for az, el in ((30, 10), (90, 5), (200, 25)):
        pose = look_at(az, el, 2.6 * max(t.dimensions_m), target=(0, 0, t.dimensions_m[2] / 2))
        a = r.render(t.render, pose, K).mask
        b = r.render(t.search, pose, K).mask
        iou = (a & b).sum() / (a | b).sum()
        assert iou > 0.9, (az, el, iou)


@pytest.mark.parametrize("cid", CATEGORIES)
def test_search_and_render_edges_agree(cid):
    # Pose search matches the search mesh's edges to images of real (detailed) vehicles:
    # its creases must be the render mesh's, within 2 px, both ways.
    t = get_template(cid)
    K = Intrinsics.default(320, 240)
    r = get_renderer()
    for az, el in ((30, 10), (90, 5), (0, 10), (250, 30)):
        pose = look_at(az, el, 2.4 * max(t.dimensions_m), target=(0, 0, t.dimensions_m[2] / 2))
        es = r.render(t.search, pose, K).edges
        er = r.render(t.render, pose, K).edges
        d_to_r = cv2.distanceTransform((~er).astype(np.uint8), cv2.DIST_L2, 3)
        d_to_s = cv2.distanceTransform((~es).astype(np.uint8), cv2.DIST_L2, 3)
        assert (d_to_r[es] <= 2).mean() > 0.95, (az, el)
        assert (d_to_s[er] <= 2).mean() > 0.95, (az, el)


def test_side_view_shows_windows_wheels_and_body():
    t = get_template("sedan")
    g = get_renderer().render(t.render, look_at(90, 5, 12, target=(0, 0, 0.7)), Intrinsics.default(320, 240))
    counts = np.bincount(g.part[g.mask].astype(np.int64), minlength=4)
    assert counts[PART_BODY] > counts[PART_WINDOW] > 0 and counts[PART_WHEEL] > 0
