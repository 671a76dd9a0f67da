"""The fit pipeline: JSON contract, round trips through fit_image, storage, errors, previews."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest

from engine.core.camera import Intrinsics, Pose, look_at
from engine.core.errors import InputError, NotFoundError
from engine.core.mesh import PART_BODY
from engine.core.sh import direction_from_angles, sh_from_light, shading
from engine.matching.fit import Fit, fit_image
from engine.matching.previews import preview_albedo, preview_overlay, preview_rerendered
from engine.matching.work_view import FIT_MAX_SIDE, WORK_LONG_SIDE, parse_bbox
from engine.sim.synth import render_image
from engine.templates.registry import get_template

FIT_KEYS = {
    "model",
    "front_rear",
    "category",
    "shape",
    "confidence",
    "candidates",
    "model_scores",
    "pose",
    "intrinsics",
    "chamfer_px",
    "albedo",
    "paint",
    "sh",
    "spectrum",
    "bbox",
    "timings_ms",
    "template_views",
}


def _synth(
    model="sedan", size=(320, 240), albedo=(0.6, 0.2, 0.1), light=(30, 40), ambient=0.25, az=35, el=15, dist=9.0, **kw
):
    K = Intrinsics.default(*size)
    sh = np.repeat(sh_from_light(direction_from_angles(*light), 1.0, ambient), len(albedo), axis=0)
    pose = look_at(az, el, dist)
    s = render_image(get_template(model), pose, K, albedo, sh, background="clutter", noise_std=0.003, **kw)
    return s, pose, sh


@pytest.fixture(scope="module")
def sedan_fit():
    s, pose, sh = _synth()
    return s, pose, sh, fit_image(s.image, "visible", model="sedan", pose=pose)


# ----------------------------------------------------------------------------- smoke


def test_fit_json_is_the_contract(sedan_fit):
    s, pose, sh, fit = sedan_fit
    j = json.loads(json.dumps(fit.to_json()))
    assert set(j) == FIT_KEYS
    assert j["model"] == "sedan" and j["spectrum"] == "visible" and j["model_scores"] == {}
    assert set(j["pose"]) == {"R", "t", "azimuth_deg", "elevation_deg", "distance_m"}
    assert j["pose"]["azimuth_deg"] == pytest.approx(35.0)
    assert j["intrinsics"] == {"fx": 384.0, "fy": 384.0, "cx": 159.5, "cy": 119.5}
    assert len(j["albedo"]) == 3 and np.array(j["sh"]).shape == (3, 9)
    assert set(j["paint"]) == {"lab", "name"} and 0 <= j["paint"]["lab"][0] <= 100  # the swatch, CIELAB
    assert set(j["timings_ms"]) == {"model_selection", "pose", "albedo", "lighting", "total"}
    assert j["timings_ms"]["total"] >= j["timings_ms"]["albedo"] > 0
    x, y, w, h = j["bbox"]
    bb = s.gbuf.bbox
    assert abs(x - bb[0]) <= 2 and abs(y - bb[1]) <= 2 and abs(w - bb[2]) <= 3 and abs(h - bb[3]) <= 3
    # Given model + pose: Eq. 1.1 of that pose on clean synthetic edges is small.
    assert j["chamfer_px"] is not None and j["chamfer_px"] < 3.0
    assert max(fit.crop.shape[:2]) == WORK_LONG_SIDE


def test_fit_json_names_category_shape_and_confidence(sedan_fit):
    s, pose, sh, fit = sedan_fit
    j = fit.to_json()
    assert j["category"] == "sedan"
    assert j["shape"]["dimensions_m"] == pytest.approx(list(fit.template.dimensions_m), abs=1e-3)
    assert set(j["shape"]["params"]) == {"length_scale", "width_scale", "height_scale"}
    assert j["confidence"] == 1.0  # the caller's pose is taken as the truth
    assert j["candidates"] == []  # only a search without a box reports what else it saw
    assert j["front_rear"] == {"view": "front", "p": 1.0}  # azimuth 35: the front; the caller's pose
    back = Fit.loads(fit.dumps())
    assert back.confidence == 1.0 and back.to_json()["category"] == "sedan"


@pytest.mark.slow
def test_a_fit_without_a_box_lists_its_candidates_and_stores_them():
    s, pose, sh = _synth(az=120, el=20)
    fit = fit_image(s.image, "visible")
    cands = fit.to_json()["candidates"]
    assert cands and cands[0]["fitted"] and cands[0]["model"] == fit.model
    assert set(cands[0]) == {"bbox", "model", "azimuth_deg", "cost", "fitted", "confidence"}
    assert Fit.loads(fit.dumps()).to_json()["candidates"] == cands


# ----------------------------------------------------------------------------- feature


def test_fit_round_trip_albedo_and_shading(sedan_fit):
    s, pose, sh, fit = sedan_fit
    assert np.allclose(fit.albedo, [0.6, 0.2, 0.1], rtol=0.02)
    n = s.gbuf.normals[s.body_mask]
    truth = shading(n, sh)
    assert np.sqrt(((shading(n, fit.sh) - truth) ** 2).mean()) < 0.02 * np.sqrt((truth**2).mean())
    body = fit.template.render.face_parts == 0
    seen = body & (fit.albedo_count > 0)
    assert np.allclose(np.median(fit.albedo_map[seen], axis=0), [0.6, 0.2, 0.1], rtol=0.02)


@pytest.mark.parametrize("model,albedo,light", [("truck", (0.55,), (60, 45)), ("compact", (0.3,), (300, 30))])
def test_nir_fit(model, albedo, light):
    s, pose, sh = _synth(model, albedo=albedo, light=light)
    fit = fit_image(s.image, "nir", model=model, pose=pose)
    assert fit.to_json()["spectrum"] == "nir" and len(fit.albedo) == 1 and fit.sh.shape == (1, 9)
    assert fit.albedo[0] == pytest.approx(albedo[0], rel=0.02)


def test_large_crop_uses_area_averaged_basis():
    """A 640x480 frame whose vehicle crop exceeds FIT_MAX_SIDE still fits within 2 %."""
    s, pose, sh = _synth("suv", size=(640, 480), albedo=(0.25, 0.45, 0.65), light=(140, 35), dist=8.0)
    assert s.gbuf.bbox[2] > FIT_MAX_SIDE
    fit = fit_image(s.image, "visible", model="suv", pose=pose)
    assert np.allclose(fit.albedo, [0.25, 0.45, 0.65], rtol=0.02)


def test_intrinsics_and_pose_text_are_accepted(sedan_fit):
    s, pose, sh, _ = sedan_fit
    fit = fit_image(
        s.image,
        model="sedan",
        pose=json.dumps({"azimuth_deg": 35, "elevation_deg": 15, "distance_m": 9}),
        intrinsics="384,384,159.5,119.5",
    )
    assert np.allclose(fit.albedo, [0.6, 0.2, 0.1], rtol=0.02)


def test_pose_search_path_when_no_pose_is_given():
    s, pose, sh = _synth()
    fit = fit_image(s.image, "visible", bbox=s.gbuf.bbox)
    j = fit.to_json()
    assert j["model"] in ("sedan", "compact")  # the two share a silhouette family
    assert len(j["model_scores"]) >= 2 and j["timings_ms"]["pose"] > 0
    assert j["bbox"] == list(s.gbuf.bbox)
    assert abs(j["pose"]["azimuth_deg"] - 35) < 15
    assert np.allclose(fit.albedo, [0.6, 0.2, 0.1], rtol=0.1)
    # The search says which end it sees and how sure it is that the fit is not turned round.
    assert j["front_rear"]["view"] == "front" and 0.5 < j["front_rear"]["p"] <= 1.0
    assert Fit.loads(fit.dumps()).to_json()["front_rear"] == j["front_rear"]


def test_model_alone_searches_that_templates_pose(sedan_fit):
    s, pose, sh, _ = sedan_fit
    fit = fit_image(s.image, "visible", model="sedan")
    assert fit.model == "sedan" and list(fit.model_scores) == ["sedan"]
    assert abs(fit.pose.azimuth_deg - 35) < 10
    assert np.allclose(fit.albedo, [0.6, 0.2, 0.1], rtol=0.05)


def test_dumps_loads_round_trip(sedan_fit):
    fit = sedan_fit[3]
    back = Fit.loads(fit.dumps())
    assert back.to_json() == fit.to_json()
    assert np.array_equal(np.isnan(back.albedo_map), np.isnan(fit.albedo_map))
    assert np.allclose(back.albedo_map[fit.albedo_count > 0], fit.albedo_map[fit.albedo_count > 0])
    assert np.array_equal(back.raw_count, fit.raw_count)
    assert np.abs(back.crop - fit.crop).max() < 1e-4
    assert back.crop_intrinsics == fit.crop_intrinsics and back.template is fit.template
    assert np.array_equal(back.match_albedo, fit.match_albedo)
    assert len(fit.dumps()) < 600_000


def test_fit_carries_the_comparable_map_and_old_fits_rebuild_it(sedan_fit):
    """fit_image builds the regularised map; a stored fit from before it existed (no
    ``match_albedo`` in its npz) rebuilds the same map on first use."""
    fit = sedan_fit[3]
    F = fit.template.render.n_triangles
    assert fit.match_albedo.shape == (F, 3) and np.isfinite(fit.match_albedo).all()
    body = fit.template.render.face_parts == PART_BODY
    assert np.allclose(np.median(fit.match_albedo[body], axis=0), [0.6, 0.2, 0.1], rtol=0.03)
    z = dict(np.load(io.BytesIO(fit.dumps())))
    del z["match_albedo"]
    buf = io.BytesIO()
    np.savez_compressed(buf, **z)
    old = Fit.loads(buf.getvalue())
    assert old.match_albedo is None
    assert np.allclose(old.comparable_albedo(), fit.match_albedo, atol=1e-6)


def test_previews(sedan_fit):
    s, pose, sh, fit = sedan_fit
    ov = preview_overlay(fit, s.image)
    rr = preview_rerendered(fit, s.image)
    al = preview_albedo(fit, s.image)
    for p in (ov, rr, al):
        assert p.shape == (240, 320, 3) and np.isfinite(p).all()
    assert (np.abs(ov - [0.1, 1.0, 0.2]).sum(-1) < 1e-6).sum() > 200  # green edges drawn
    m = s.body_mask
    assert np.abs(rr[m] - s.image[m]).mean() < 0.03  # the re-rendering looks like the image
    assert np.abs(rr[~s.gbuf.mask] - s.image[~s.gbuf.mask]).max() == 0  # background kept


# ----------------------------------------------------------------------------- exception


def test_unknown_model_is_not_found(sedan_fit):
    with pytest.raises(NotFoundError):
        fit_image(sedan_fit[0].image, model="hovercraft", pose=sedan_fit[1])


@pytest.mark.parametrize(
    "pose,match",
    [
        (Pose(np.eye(3), [0.0, 0.0, -20.0]), "behind the camera"),
        (Pose(np.eye(3), [40.0, 0.0, 10.0]), "outside the image"),
        ({"azimuth_deg": 0, "elevation_deg": 0, "distance_m": 1.0}, "behind the camera"),
    ],
)
def test_bad_pose_is_an_input_error(sedan_fit, pose, match):
    with pytest.raises(InputError, match=match):
        fit_image(sedan_fit[0].image, model="sedan", pose=pose)


def test_bad_inputs(sedan_fit):
    img, pose = sedan_fit[0].image, sedan_fit[1]
    with pytest.raises(InputError, match="channel"):
        fit_image(img, "nir", model="sedan", pose=pose)
    with pytest.raises(InputError, match="needs a model"):
        fit_image(img, pose=pose)
    with pytest.raises(InputError, match="JSON"):
        fit_image(img, model="sedan", pose="{not json")
    with pytest.raises(InputError):
        fit_image(np.zeros((0, 0, 3), np.float32), model="sedan", pose=pose)
    with pytest.raises(InputError, match="spectrum"):
        fit_image(img, "uv", model="sedan", pose=pose)


def test_parse_bbox():
    assert parse_bbox("10,20,30,40", 320, 240) == (10, 20, 30, 40)
    assert parse_bbox([300, 200, 100, 100], 320, 240) == (300, 200, 20, 40)
    for bad in ("1,2,3", "a,b,c,d", "0,0,-5,10", "1000,1000,10,10"):
        with pytest.raises(InputError):
            parse_bbox(bad, 320, 240)
