"""Per-part residuals: the regions of a template, and where two known-pose fits differ."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.camera import Intrinsics, look_at
from engine.core.mesh import PART_BODY
from engine.decision.residuals import LEAF_REGIONS, REGIONS, face_regions, part_residuals, preview_residual
from engine.matching.fit import fit_image
from engine.matching.match import match_fits
from engine.sim.galleries import Light, face_albedo, paper_vehicles, render_vehicle
from engine.templates.registry import get_template

K = Intrinsics.default(320, 240)
VEHICLES = {v.vehicle_id.split("_")[0]: v for v in paper_vehicles()}


def _fit(vehicle: str, azimuth: float, seed: int, elevation: float = 25.0):
    v = VEHICLES[vehicle]
    t = get_template(v.template)
    pose = look_at(azimuth, elevation, 2.0 * t.dimensions_m[0], (0.0, 0.0, t.dimensions_m[2] / 2))
    light = Light(np.array([0.3, -0.4, 0.85]) / np.linalg.norm([0.3, -0.4, 0.85]), np.full(3, 0.7), np.full(3, 0.25))
    img, _ = render_vehicle(
        t,
        face_albedo(t, v, "visible"),
        pose,
        K,
        light.sh(pose),
        np.random.default_rng(seed),
        background="gradient",
        noise_std=0.005,
    )
    return fit_image(img, "visible", model=v.template, pose={"R": pose.R.tolist(), "t": pose.t.tolist()}, intrinsics=K)


@pytest.fixture(scope="module")
def fits():
    return {"red_a": _fit("v0", 40, 1), "red_b": _fit("v0", 60, 2), "white_roof": _fit("v2", 60, 3)}


# --------------------------------------------------------------------------- smoke


@pytest.mark.slow
def test_answer_lists_every_region(fits):
    res = match_fits(fits["red_a"], fits["red_b"])
    out = part_residuals(res, fits["red_a"], fits["red_b"])
    assert set(out["regions"]) == set(REGIONS)
    for r in out["regions"].values():
        assert set(r) == {"value", "pixels", "share"} and r["pixels"] >= 0
    img = preview_residual(res, fits["red_b"], out)
    assert img.shape == fits["red_b"].crop.shape[:2] + (3,) and 0 <= img.min() and img.max() <= 1


# --------------------------------------------------------------------------- feature


def test_regions_of_a_sedan_follow_its_geometry():
    mesh = get_template("sedan").render
    code = face_regions(mesh)
    body = mesh.face_parts == PART_BODY
    z = mesh.vertices[mesh.faces][:, :, 2].mean(1)
    roof, bonnet = code == LEAF_REGIONS.index("roof"), code == LEAF_REGIONS.index("bonnet_boot")
    sides = code == LEAF_REGIONS.index("sides")
    assert roof.any() and bonnet.any() and sides.any()
    assert z[roof].min() > z[bonnet].max() - 1e-6  # the roof lies above the bonnet and boot
    assert np.all(body[roof | bonnet | sides])  # only body faces get body regions
    assert np.all(np.abs(mesh.face_normals[sides, 1]) > 0.5)
    assert np.all(code[~body] == LEAF_REGIONS.index("glass_wheels_lights"))


def test_a_white_roof_shows_up_on_the_roof(fits):
    same = part_residuals(match_fits(fits["red_a"], fits["red_b"]), fits["red_a"], fits["red_b"])
    roof = part_residuals(match_fits(fits["red_a"], fits["white_roof"]), fits["red_a"], fits["white_roof"])
    assert roof["most_different"] == "roof"
    r_roof, r_same = roof["regions"]["roof"]["value"], same["regions"]["roof"]["value"]
    assert r_roof > 3 * r_same
    assert roof["regions"]["roof"]["value"] > roof["regions"]["sides"]["value"]
    # The shares split the squared distance over the leaf regions.
    assert sum(roof["regions"][k]["share"] for k in LEAF_REGIONS) == pytest.approx(1.0, abs=0.02)


def test_region_values_average_back_to_the_pattern_distance(fits):
    res = match_fits(fits["red_a"], fits["white_roof"], "uniform_albedo")
    out = part_residuals(res, fits["red_a"], fits["white_roof"])
    r = out["map"][np.isfinite(out["map"])]
    assert np.sqrt(r.mean()) == pytest.approx(res.nmd, rel=1e-3)


def test_the_heat_map_is_red_where_the_roof_differs(fits):
    ref, tgt = fits["red_a"], fits["white_roof"]
    res = match_fits(ref, tgt)
    out = part_residuals(res, ref, tgt)
    img = preview_residual(res, tgt, out)
    roof = out["codes"] == LEAF_REGIONS.index("roof")
    sides = out["codes"] == LEAF_REGIONS.index("sides")
    ok = np.isfinite(out["map"])
    redness = img[..., 0] - img[..., 2]
    assert redness[roof & ok].mean() > redness[sides & ok].mean() + 0.1


def test_the_heat_map_draws_each_part_in_its_legend_colour(fits):
    """The viewer's legend and part chips draw _heat_colour(value / HEAT_MAX): the map must show
    exactly those colours on the scored parts (no blend that turns them grey or olive)."""
    from engine.decision.residuals import HEAT_MAX, _heat_colour

    ref, tgt = fits["red_a"], fits["white_roof"]
    res = match_fits(ref, tgt)
    out = part_residuals(res, ref, tgt)
    img = preview_residual(res, tgt, out)
    ok = np.isfinite(out["map"])
    checked = 0
    for name in LEAF_REGIONS:
        val = out["regions"][name]["value"]
        sel = ok & (out["codes"] == LEAF_REGIONS.index(name))
        if val is None or not sel.any():
            continue
        want = _heat_colour(np.array([val / HEAT_MAX]))[0]
        near = np.abs(img[sel] - want).max(axis=-1) < 1e-6
        outline = (img[sel] == 1.0).all(axis=-1)  # the white outline of the worst part
        assert (near | outline).all() and near.mean() > 0.5, (name, near.mean())
        checked += 1
    assert checked >= 3
