"""Adapted shape: stretched templates, their use by the fit, and the round trip through it."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.mesh import LabeledMesh
from engine.core.sh import direction_from_angles, sh_from_light
from engine.matching.fit import Fit, fit_image
from engine.sim.pose_cases import angle_error_deg
from engine.sim.synth import render_image
from engine.templates.registry import get_template
from engine.templates.shape import HEIGHT_SCALES, height_scale_of, height_variants, shape_params, stretched

# ----------------------------------------------------------------------------- smoke


def test_stretched_sedan_worked_number():
    sedan = get_template("sedan")
    tall = stretched(sedan, 1.2)
    L, W, H = sedan.dimensions_m
    assert tall.dimensions_m == pytest.approx((L, W, 1.2 * H))
    assert tall.id == "sedan" and tall.category == "sedan" and height_scale_of(tall) == 1.2
    # About the ground: z = 0 stays, z = 1 m moves to 1.2 m.
    v0, v1 = sedan.render.vertices, tall.render.vertices
    assert np.allclose(v1[:, :2], v0[:, :2]) and np.allclose(v1[:, 2], 1.2 * v0[:, 2])
    assert shape_params(tall) == {
        "params": {"length_scale": 1.0, "width_scale": 1.0, "height_scale": 1.2},
        "dimensions_m": [round(L, 3), round(W, 3), round(1.2 * H, 3)],
    }


def test_same_triangles_so_texel_maps_compare():
    sedan, tall = get_template("sedan"), stretched(get_template("sedan"), 1.4)
    for a, b in ((sedan.render, tall.render), (sedan.search, tall.search)):
        assert np.array_equal(a.faces, b.faces) and np.array_equal(a.face_parts, b.face_parts)
        assert a.key != b.key  # the renderer caches by key: distinct geometry, distinct key


def test_stretched_normals_match_a_rebuild():
    tall = stretched(get_template("compact"), 1.4)
    m = tall.search
    rebuilt = LabeledMesh("rebuilt", m.vertices, m.faces, m.face_parts, crease_angle_deg=m.crease_angle_deg)
    cos = np.sum(m.corner_normals * rebuilt.corner_normals, axis=-1)
    assert np.allclose(np.linalg.norm(m.corner_normals, axis=-1), 1.0)
    assert np.median(cos) > 0.999 and np.mean(cos > 0.95) > 0.97


# ----------------------------------------------------------------------------- exception


def test_bad_scales_are_refused():
    sedan = get_template("sedan")
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError):
            stretched(sedan, bad)
    with pytest.raises(ValueError, match="unstretched"):
        stretched(stretched(sedan, 1.2), 1.2)


# ----------------------------------------------------------------------------- cardinality


def test_variants_per_category():
    assert [height_scale_of(v) for v in height_variants(get_template("suv"))] == list(HEIGHT_SCALES)
    assert height_variants(get_template("truck")) == []
    assert height_variants(stretched(get_template("suv"), 1.2)) == []
    # One variant per (template, scale), and 1.0 is the template itself.
    sedan = get_template("sedan")
    assert stretched(sedan, 1.2) is stretched(sedan, 1.2) and stretched(sedan, 1.0) is sedan


# ----------------------------------------------------------------------------- feature


@pytest.fixture(scope="module")
def tall_sedan_fit():
    """A sedan 1.4x its height (a toy's or an MPV's tall cabin) rendered at a known pose, fitted
    in its box with the sedan only: the adapted shape has to be found with the pose."""
    K = Intrinsics.default(320, 240)
    truth = stretched(get_template("sedan"), 1.4)
    pose = look_at(40, 12, 9.0)
    sh = np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.25), 3, axis=0)
    s = render_image(truth, pose, K, (0.6, 0.2, 0.1), sh, background="clutter", noise_std=0.003)
    return s, pose, fit_image(s.image, "visible", bbox=s.gbuf.bbox, intrinsics=K, model="sedan", adapted_shape=True)


def test_round_trip_recovers_the_height(tall_sedan_fit):
    s, pose, fit = tall_sedan_fit
    assert fit.model == "sedan" and fit.height_scale == pytest.approx(1.4)
    assert angle_error_deg(fit.pose.azimuth_deg, 40.0) < 10.0
    j = fit.to_json()
    assert j["shape"]["params"]["height_scale"] == pytest.approx(1.4)
    assert j["shape"]["dimensions_m"][2] == pytest.approx(1.4 * get_template("sedan").dimensions_m[2], abs=1e-3)


def test_stored_fit_keeps_its_shape(tall_sedan_fit):
    _, _, fit = tall_sedan_fit
    back = Fit.loads(fit.dumps())
    assert back.height_scale == pytest.approx(1.4)
    assert back.template.dimensions_m == pytest.approx(fit.template.dimensions_m)
    # A template handed to loads is stretched to the stored shape as well.
    again = Fit.loads(fit.dumps(), template=get_template("sedan"))
    assert again.template.dimensions_m == pytest.approx(fit.template.dimensions_m)


@pytest.mark.slow
def test_without_stretch_no_variant_is_tried(tall_sedan_fit, monkeypatch):
    """The default search (stretch off) never asks for a stretched variant, with a box or
    without one, so its fits are the templates' own heights whatever the vehicle."""
    import engine.pose.in_box as in_box
    import engine.pose.no_box as no_box

    def refuse(template):
        raise AssertionError("a stretched variant was asked for with stretch off")

    monkeypatch.setattr(in_box, "height_variants", refuse)
    monkeypatch.setattr(no_box, "height_variants", refuse)
    s, _, _ = tall_sedan_fit
    K = Intrinsics.default(320, 240)
    boxed = fit_image(s.image, "visible", bbox=s.gbuf.bbox, intrinsics=K, model="sedan")
    located = fit_image(s.image, "visible", intrinsics=K, model="sedan")
    assert boxed.height_scale == located.height_scale == 1.0


@pytest.mark.slow
def test_without_a_box_the_height_is_found_too(tall_sedan_fit):
    s, _, _ = tall_sedan_fit
    fit = fit_image(s.image, "visible", intrinsics=Intrinsics.default(320, 240), model="sedan", adapted_shape=True)
    assert fit.height_scale == pytest.approx(1.4)
    assert angle_error_deg(fit.pose.azimuth_deg, 40.0) < 10.0


def test_a_stored_shape_is_checked(tall_sedan_fit):
    """A stored fit whose shape is malformed or not positive is refused with a sentence, and
    a template stretched otherwise than the stored fit is not silently taken."""
    import io
    import json

    from engine.core.errors import InputError

    _, _, fit = tall_sedan_fit

    def with_shape(shape):
        z = dict(np.load(io.BytesIO(fit.dumps()), allow_pickle=False))
        meta = json.loads(bytes(z["meta"]).decode())
        meta["shape"] = shape
        z["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        buf = io.BytesIO()
        np.savez_compressed(buf, **z)
        return buf.getvalue()

    for bad in ("tall", {"params": {"height_scale": "x"}}, {"params": {"height_scale": -1.0}}):
        with pytest.raises(InputError, match="shape|height scale"):
            Fit.loads(with_shape(bad))
    with pytest.raises(InputError, match="stretched"):
        Fit.loads(fit.dumps(), template=stretched(get_template("sedan"), 1.2))
    assert Fit.loads(with_shape(None)).height_scale == 1.0  # stored before shapes existed


def test_unstretched_sedan_keeps_its_height():
    K = Intrinsics.default(320, 240)
    pose = look_at(40, 12, 9.0)
    sh = np.repeat(sh_from_light(direction_from_angles(30, 40), 1.0, 0.25), 3, axis=0)
    s = render_image(get_template("sedan"), pose, K, (0.6, 0.2, 0.1), sh, background="clutter", noise_std=0.003)
    fit = fit_image(s.image, "visible", bbox=s.gbuf.bbox, intrinsics=K, model="sedan", adapted_shape=True)
    assert fit.height_scale == 1.0


def test_two_heights_of_one_template_compare_on_the_targets_mesh(tall_sedan_fit):
    """A reference at one height is drawn with the target's mesh of the same template (the same
    triangles), so the comparison covers the target's pixels; another template keeps its own."""
    from engine.matching.match import drawn_mesh, match_fits

    s, _, tall = tall_sedan_fit
    plain = fit_image(s.image, "visible", bbox=s.gbuf.bbox, intrinsics=Intrinsics.default(320, 240), model="sedan")
    assert drawn_mesh(tall.template, plain) is plain.template.render
    assert drawn_mesh(plain.template, tall) is tall.template.render
    assert drawn_mesh(get_template("suv"), tall) is get_template("suv").render
    res = match_fits(tall, plain)
    assert np.isfinite(res.nmd) and res.mask.sum() > 100


def test_part_residuals_use_the_mesh_the_reference_was_drawn_with(tall_sedan_fit):
    """The per-part residual labels the pixels the relit reference covers: with a stretched
    reference and an unstretched target that is the target's mesh, not the taller outline."""
    from engine.decision.residuals import _pixel_regions, part_residuals
    from engine.matching.match import match_fits

    s, _, tall = tall_sedan_fit
    plain = fit_image(s.image, "visible", bbox=s.gbuf.bbox, intrinsics=Intrinsics.default(320, 240), model="sedan")
    res = match_fits(tall, plain)
    regions = _pixel_regions(tall, plain)
    assert np.array_equal(regions >= 0, plain.crop_gbuf().mask)
    assert (regions[res.mask] >= 0).all()
    body = part_residuals(res, tall, plain)["regions"]["body"]
    assert body["pixels"] > 100 and np.isfinite(body["value"])
