"""Synthetic gallery sets: layout, ground truth, per-triangle albedo, NIR, regeneration cache."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from engine.core.camera import Intrinsics, Pose, look_at
from engine.core.mesh import PART_BODY
from engine.core.sh import sh_from_light, shading
from engine.evaluation.recognition_eval import load_galleries, read_gallery_image
from engine.render.renderer import get_renderer
from engine.sim import galleries as gs
from engine.templates.registry import get_template

SMALL = [v for v in gs.paper_vehicles() if v.vehicle_id.startswith(("v0", "v2", "v6"))]


@pytest.fixture(scope="module")
def small_set(tmp_path_factory):
    return gs.simulate_gallery_set(
        tmp_path_factory.mktemp("sim") / "set", vehicles=SMALL, images_per_vehicle=4, size=(200, 150), seed=5
    )


# --------------------------------------------------------------------------- smoke


def test_layout_and_manifest(small_set):
    g = load_galleries(small_set)
    assert g.vehicle_ids == [v.vehicle_id for v in SMALL] and g.spectrum == "visible"
    assert g.counts.tolist() == [4, 4, 4]
    img, _ = read_gallery_image(g.paths[0], g.spectrum)
    assert img.shape == (150, 200, 3)
    m = json.loads((small_set / "manifest.json").read_text())
    assert m["protocol"] == "galleries" and len(m["images"]) == 12
    assert {r["vehicle_id"] for r in m["images"]} == set(g.vehicle_ids)
    assert m["vehicles"][1]["roof_albedo"] == list(gs.WHITE)


def test_paper_set_has_its_confusers():
    vs = gs.paper_vehicles()
    assert len(vs) == 9 and len({v.vehicle_id for v in vs}) == 9
    by_template = {}
    for v in vs:
        by_template.setdefault(v.template, set()).add(v.body_rgb)
    assert any(len(c) > 1 for c in by_template.values())  # same template, other colour
    colours = {}
    for v in vs:
        colours.setdefault(v.body_rgb, set()).add(v.template)
    assert any(len(t) > 1 for t in colours.values())  # same colour, other template
    assert sum(v.roof_rgb is not None for v in vs) >= 2  # two-tone vehicles


# --------------------------------------------------------------------------- feature


def test_views_follow_the_protocol(small_set):
    m = json.loads((small_set / "manifest.json").read_text())
    for vid in {r["vehicle_id"] for r in m["images"]}:
        recs = [r for r in m["images"] if r["vehicle_id"] == vid]
        az = np.sort([r["pose"]["azimuth_deg"] for r in recs])
        gaps = np.diff(np.r_[az, az[0] + 360])
        assert gaps.max() < 360 / len(recs) + 31  # spread round the full circle
        for r in recs:
            assert 5 - 1e-6 <= r["pose"]["elevation_deg"] <= 35 + 1e-6
            tpl = get_template(r["template"])
            assert r["pose"]["distance_m"] >= gs.MIN_DISTANCE_LENGTHS * tpl.dimensions_m[0] - 1e-6
            x, y, w, h = r["bbox"]
            assert w <= 0.75 * 200 + 4 and h <= 0.85 * 150 + 4 and x >= 0 and y >= 0


def test_azimuth_arc(tmp_path):
    out = gs.simulate_gallery_set(
        tmp_path / "arc", vehicles=SMALL[:1], images_per_vehicle=4, size=(96, 72), seed=2, azimuth_span_deg=90
    )
    az = [r["pose"]["azimuth_deg"] for r in json.loads((out / "manifest.json").read_text())["images"]]
    spread = [(a - az[0] + 180) % 360 - 180 for a in az]
    assert max(spread) - min(spread) == pytest.approx(90, abs=10)


def test_manifest_pose_reproduces_the_vehicle(small_set):
    m = json.loads((small_set / "manifest.json").read_text())
    r = m["images"][5]
    k = r["intrinsics"]
    K = Intrinsics(k["fx"], k["fy"], k["cx"], k["cy"], k["width"], k["height"])
    g = get_renderer().render(get_template(r["template"]).render, Pose.from_dict(r["pose"]), K)
    assert list(g.bbox) == r["bbox"]
    # The manifest's SH is the sun of its camera-frame direction.
    light = r["light"]
    R = np.array(r["pose"]["R"])
    assert np.allclose(R @ np.array(light["direction_vehicle"]), light["direction_camera"])
    assert np.allclose(sh_from_light(light["direction_camera"], light["intensity"], light["ambient"]), r["sh"])


def test_two_tone_roof_round_trip():
    """Noise-free render: pixel / shading gives back each triangle's albedo, roof and body."""
    veh = next(v for v in gs.paper_vehicles() if v.vehicle_id.startswith("v2"))
    tpl = get_template(veh.template)
    albedo = gs.face_albedo(tpl, veh, "visible")
    K = Intrinsics.default(240, 180)
    pose = look_at(40, 30, 2.2 * tpl.dimensions_m[0], (0, 0, 0.7))
    sh = sh_from_light(pose.R @ np.array([0.3, 0.4, 0.87]), 0.7, 0.25)
    img, bbox = gs.render_vehicle(
        tpl, albedo, pose, K, sh, np.random.default_rng(0), background="black", noise_std=0.0, shadow=False
    )
    g = get_renderer().render(tpl.render, pose, K)
    body = g.mask & (g.part == PART_BODY)
    shade = shading(g.normals[body], sh)
    ok = shade.min(axis=1) > 0.2
    rec = img[body][ok] / shade[ok]
    truth = albedo[g.tri[body][ok]]
    assert np.abs(rec - truth).max() < 0.01  # only 8-bit-free float rounding here
    is_roof = np.all(truth == gs.WHITE, axis=1)
    assert 0.05 < is_roof.mean() < 0.6  # roof and pillars seen from 30 deg up
    assert np.allclose(rec[~is_roof].mean(0), veh.body_rgb, atol=0.01)


def test_nir_set_is_one_channel(tmp_path):
    out = gs.simulate_gallery_set(
        tmp_path / "nir", "nir", vehicles=SMALL[:2], images_per_vehicle=2, size=(160, 120), seed=1
    )
    assert (out / "spectrum.txt").read_text().strip() == "nir"
    g = load_galleries(out)
    assert g.spectrum == "nir"
    raw = cv2.imread(str(g.paths[0]), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 2
    img, _ = read_gallery_image(g.paths[0], "nir")
    assert img.shape == (120, 160, 1)
    m = json.loads((out / "manifest.json").read_text())
    assert m["vehicles"][1]["roof_albedo"] == [0.85] and len(m["images"][0]["sh"]) == 1


def test_regeneration_is_skipped_only_for_the_same_parameters(small_set):
    first = small_set / SMALL[0].vehicle_id / f"{SMALL[0].vehicle_id}_0.png"
    stamp = first.stat().st_mtime_ns
    gs.simulate_gallery_set(small_set, vehicles=SMALL, images_per_vehicle=4, size=(200, 150), seed=5)
    assert first.stat().st_mtime_ns == stamp
    before = first.read_bytes()
    gs.simulate_gallery_set(small_set, vehicles=SMALL, images_per_vehicle=4, size=(200, 150), seed=6)
    assert first.read_bytes() != before


def test_same_seed_same_images(tmp_path):
    a = gs.simulate_gallery_set(tmp_path / "a", vehicles=SMALL[:2], images_per_vehicle=2, size=(96, 72), seed=3)
    b = gs.simulate_gallery_set(tmp_path / "b", vehicles=SMALL[:2], images_per_vehicle=2, size=(96, 72), seed=3)
    for p in sorted(a.glob("*/*.png")):
        assert p.read_bytes() == (b / p.relative_to(a)).read_bytes()


# --------------------------------------------------------------------------- exceptions


def test_bad_spectrum(tmp_path):
    with pytest.raises(ValueError):
        gs.simulate_gallery_set(tmp_path, "thermal")
