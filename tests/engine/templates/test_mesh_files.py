"""User templates from $VMATCH_TEMPLATES_DIR, tried on the shared Kenney car kit (read in place)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.errors import InputError, NotFoundError
from engine.core.mesh import PART_BODY, PART_LIGHT, PART_WHEEL
from engine.render.renderer import get_renderer
from engine.templates import mesh_files as ct
from engine.templates import registry
from engine.templates.loft import signed_volume
from engine.templates.registry import CATEGORIES, get_template, list_templates

KENNEY_AXES = {"up_axis": "+y", "forward_axis": "+z"}  # the kit's README: Y-up, length along Z


@pytest.fixture(scope="module")
def kenney(shared_data):
    return shared_data / "kenney-car-kit"


def _write(folder, name, spec):
    p = folder / f"{name}.json"
    p.write_text(json.dumps(spec))
    return p


@pytest.fixture
def sedan_json(tmp_path, kenney):
    return _write(
        tmp_path,
        "kenney-sedan",
        {
            "category": "sedan",
            "file": str(kenney / "obj" / "sedan.obj"),
            **KENNEY_AXES,
            "length_m": 4.7,
            "parts": {"wheel": ["wheel*"]},
            "search_triangles": 900,
        },
    )


# ---- smoke -----------------------------------------------------------------------------


def test_kenney_obj_loads_into_the_vehicle_frame(sedan_json):
    t = ct.load_template(sedan_json)
    assert t.id == "kenney-sedan" and t.category == "sedan" and t.source.startswith("user:")
    V = t.render.vertices
    lo, hi = V.min(0), V.max(0)
    assert hi[0] - lo[0] == pytest.approx(4.7)
    assert lo[2] == pytest.approx(0.0, abs=1e-9)
    assert np.allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)
    # Kenney's sedan: 1.5 wide, 1.3 high, 2.55 long (README) -> the same ratios here.
    L, W, H = t.dimensions_m
    assert W / L == pytest.approx(1.5 / 2.55, rel=0.02) and H / L == pytest.approx(1.3 / 2.55, rel=0.02)


def test_groups_become_parts_and_orientation_is_right(tmp_path, kenney):
    # Front wheels as 'wheel', the back-left one as 'light': checks +x forward and +y left.
    p = _write(
        tmp_path,
        "probe",
        {
            "category": "compact",
            "file": str(kenney / "obj" / "sedan.obj"),
            **KENNEY_AXES,
            "length_m": 4.0,
            "parts": {"wheel": ["wheel-front*"], "light": ["wheel-back-left"]},
        },
    )
    m = ct.load_template(p).render
    wheel = m.vertices[np.unique(m.faces[m.face_parts == PART_WHEEL])]
    light = m.vertices[np.unique(m.faces[m.face_parts == PART_LIGHT])]
    assert wheel[:, 0].min() > 0 and wheel[:, 1].min() < 0 < wheel[:, 1].max()
    assert light[:, 0].max() < 0 and light[:, 1].min() > 0
    assert abs(wheel[:, 2].min()) < 1e-9  # wheels touch the ground
    body = m.vertices[np.unique(m.faces[m.face_parts == PART_BODY])]
    assert body[:, 2].max() > 2 * wheel[:, 2].max()  # the roof is up


def test_glb_loads_with_node_names(tmp_path, kenney):
    p = _write(
        tmp_path,
        "box-truck",
        {
            "category": "truck",
            "file": str(kenney / "glb" / "delivery.glb"),
            **KENNEY_AXES,
            "length_m": 7.0,
            "parts": {"wheel": "wheel*"},
        },
    )
    t = ct.load_template(p)
    assert t.dimensions_m[0] == pytest.approx(7.0)
    counts = np.bincount(t.render.face_parts, minlength=4)
    assert counts[PART_WHEEL] > 0 and counts[PART_BODY] > 0


def test_mesh_beside_the_json_is_found_by_name(tmp_path, kenney):
    # Only a JSON is written; a symlink stands in for a copy of the shared OBJ.
    folder = tmp_path / "models"
    folder.mkdir()
    (folder / "suv.obj").symlink_to(kenney / "obj" / "suv.obj")
    js = _write(folder, "suv", {"category": "suv", "id": "kenney-suv", **KENNEY_AXES, "length_m": 4.7})
    assert ct.load_template(js).id == "kenney-suv"


# ---- feature ---------------------------------------------------------------------------


def test_search_mesh_is_decimated_per_part(sedan_json):
    t = ct.load_template(sedan_json)
    assert t.render.n_triangles > 900 >= t.search.n_triangles > 500
    assert set(np.unique(t.search.face_parts)) == set(np.unique(t.render.face_parts))
    assert signed_volume(t.render.vertices, t.render.faces) > 0
    assert signed_volume(t.search.vertices, t.search.faces) > 0
    # Same extent (decimation keeps the silhouette's extremes to within a few cm).
    assert np.allclose(t.search.vertices.min(0), t.render.vertices.min(0), atol=0.1)
    assert np.allclose(t.search.vertices.max(0), t.render.vertices.max(0), atol=0.1)


def test_search_mesh_keeps_the_silhouette(sedan_json):
    t = ct.load_template(sedan_json)
    K = Intrinsics.default(160, 120)
    for az, el in ((30, 10), (90, 5), (200, 25)):
        pose = look_at(az, el, 14, target=(0, 0, 1.1))
        a = get_renderer().render(t.render, pose, K).mask
        b = get_renderer().render(t.search, pose, K).mask
        assert (a & b).sum() / (a | b).sum() > 0.9


def test_vertex_clustering_fallback_keeps_parts_and_budget(sedan_json):
    t = ct.load_template(sedan_json)
    m = t.render
    sv, sf = ct._cluster(m.vertices, m.faces, 600)
    assert 0 < len(sf) <= 600
    assert np.allclose(sv.min(0), m.vertices.min(0), atol=0.2)


def test_mesh_files_join_the_list_and_render(sedan_json, monkeypatch):
    monkeypatch.setattr(registry, "_templates_dir", None)  # undone after the test
    registry.set_templates_dir(sedan_json.parent)
    ids = [t.id for t in list_templates()]
    assert ids[:5] == list(CATEGORIES) and "kenney-sedan" in ids
    t = get_template("kenney-sedan")
    assert list_templates()[-1] is t  # cached while the folder is unchanged
    g = get_renderer().render(t.search, look_at(40, 15, 14, target=(0, 0, 1.0)), Intrinsics.default(160, 120))
    assert g.mask.sum() > 500 and (g.part[g.mask] == PART_WHEEL).any()
    registry.set_templates_dir(None)
    with pytest.raises(NotFoundError):
        get_template("kenney-sedan")


def test_every_kenney_model_loads(tmp_path, kenney):
    files = sorted((kenney / "obj").glob("*.obj")) + sorted((kenney / "glb").glob("*.glb"))
    assert len(files) >= 21  # 15 OBJ + 6 GLB (the kit's README)
    for f in files:
        p = _write(
            tmp_path,
            f"{f.stem}-{f.suffix[1:]}",
            {"category": "sedan", "file": str(f), **KENNEY_AXES, "length_m": 4.5, "parts": {"wheel": ["wheel*"]}},
        )
        t = ct.load_template(p)
        counts = np.bincount(t.render.face_parts, minlength=4)
        assert counts[PART_WHEEL] > 0 and counts[PART_BODY] > 0, f.name
        assert t.search.n_triangles <= 1500
        vr = signed_volume(t.render.vertices, t.render.faces)
        vs = signed_volume(t.search.vertices, t.search.faces)
        assert vr > 0 and vs == pytest.approx(vr, rel=0.1), f.name


def test_matrix_instead_of_axes(tmp_path, kenney):
    # Same as up +y / forward +z: vehicle x = file z, vehicle y = file x, vehicle z = file y.
    p = _write(
        tmp_path,
        "m",
        {
            "category": "sedan",
            "file": str(kenney / "obj" / "sedan.obj"),
            "matrix": [[0, 0, 1], [1, 0, 0], [0, 1, 0]],
            "scale": 2.0,
        },
    )
    t = ct.load_template(p)
    assert t.dimensions_m == pytest.approx((2 * 2.55, 2 * 1.5, 2 * 1.3), abs=0.02)


# ---- exception -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "spec,needle",
    [
        ({"category": "bus"}, "'category' must be one of"),
        ({"category": "sedan", "file": "/nonexistent/x.obj"}, "not found"),
        ({"category": "sedan", "up_axis": "+q"}, "up_axis"),
        ({"category": "sedan", "up_axis": "+y", "forward_axis": "-y"}, "perpendicular"),
        ({"category": "sedan", "parts": {"tyre": ["wheel*"]}}, "unknown part"),
        ({"category": "sedan", "length_m": -3}, "length_m"),
        ({"category": "sedan", "matrix": [[1, 0], [0, 1]]}, "matrix"),
        ({"category": "sedan", "search_triangles": 5000}, "search_triangles"),
        ({"category": "sedan", "colour": "red"}, "unknown field"),
    ],
)
def test_bad_json_content_raises_input_error(tmp_path, kenney, spec, needle):
    spec = {"file": str(kenney / "obj" / "sedan.obj"), **spec}
    p = _write(tmp_path, "bad", spec)
    with pytest.raises(InputError, match=needle) as ei:
        ct.load_template(p)
    assert "bad.json" in str(ei.value)


def test_malformed_json_and_missing_mesh(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text("{category: sedan")
    with pytest.raises(InputError, match="not valid JSON"):
        ct.load_template(p)
    q = _write(tmp_path, "lonely", {"category": "sedan"})
    with pytest.raises(InputError, match="no mesh beside it"):
        ct.load_template(q)


def test_unreadable_mesh_file(tmp_path):
    (tmp_path / "junk.ply").write_bytes(b"not a ply at all")
    p = _write(tmp_path, "junk", {"category": "sedan"})
    with pytest.raises(InputError, match="junk"):
        ct.load_template(p)


def test_folder_errors(tmp_path, kenney, monkeypatch):
    with pytest.raises(InputError, match="not a folder"):
        ct.load_folder(str(tmp_path / "missing"))
    _write(tmp_path, "sedan", {"category": "sedan", "file": str(kenney / "obj" / "sedan.obj")})
    monkeypatch.setattr(registry, "_templates_dir", None)
    registry.set_templates_dir(tmp_path)
    with pytest.raises(InputError, match="taken by a built-in"):
        list_templates()
