"""POST /v1/match and /v1/recognize on synthetic renders with known model and pose."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.app.conftest import known_pose_fields, render_shot


def _png(client, url):
    r = client.get(url)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    return cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)


def test_match_same_vehicle_scores_lower_than_a_different_one(client, shot, shot2):
    other = render_shot(azimuth=60.0, elevation=15.0, light=(-0.4, -0.5, -0.75), albedo=(0.15, 0.35, 0.75), seed=1)
    same = client.post(
        "/v1/match",
        files=[shot.part("reference"), shot2.part("target")],
        data={**known_pose_fields(shot, "reference_"), **known_pose_fields(shot2, "target_")},
    )
    assert same.status_code == 200, same.text
    diff = client.post(
        "/v1/match",
        files=[shot.part("reference"), other.part("target")],
        data={**known_pose_fields(shot, "reference_"), **known_pose_fields(other, "target_")},
    )
    assert diff.status_code == 200, diff.text
    a, b = same.json(), diff.json()
    assert a["reference"]["model"] == a["target"]["model"] == "sedan"
    assert 0 <= a["nmd"] < b["nmd"], (a["nmd"], b["nmd"])
    assert a["common_pixels"] > 500
    for kind in ("relit", "target_rerendered"):
        img = _png(client, a["previews"][kind])
        assert img.ndim == 3 and min(img.shape[:2]) > 32


def test_match_refuses_an_unknown_method(client, shot):
    r = client.post(
        "/v1/match",
        files=[shot.part("reference"), shot.part("target")],
        data={"spectrum": "visible", "method": "sideways"},
    )
    assert r.status_code == 422 and "method" in r.json()["detail"]


@pytest.mark.slow
def test_recognize_ranks_the_right_gallery_first(client, shot, shot2):
    blue = render_shot(azimuth=40.0, albedo=(0.1, 0.25, 0.7), light=(0.5, -0.5, -0.7), seed=3)
    ids = {}
    for name, s in (("red", shot), ("blue", blue)):
        g = client.post("/v1/galleries", json={"name": name}).json()
        r = client.post(f"/v1/galleries/{g['id']}/images", files=[s.part()], data=known_pose_fields(s))
        assert r.status_code == 201, r.text
        ids[name] = g["id"]
    r = client.post("/v1/recognize", files=[shot2.part("probe")], data={**known_pose_fields(shot2), "top_k": "5"})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["compared"] == 2 and body["probe"]["model"] == "sedan"
    names = [m["gallery_name"] for m in body["matches"]]
    assert names == ["red", "blue"]
    nmds = [m["nmd"] for m in body["matches"]]
    assert nmds == sorted(nmds)
    assert body["matches"][0]["gallery_id"] == ids["red"]
    _png(client, body["matches"][0]["previews"]["relit"])
    # top_k cuts the list; the NIR spectrum has nothing enrolled.
    r1 = client.post("/v1/recognize", files=[shot2.part("probe")], data={**known_pose_fields(shot2), "top_k": "1"})
    assert [m["gallery_name"] for m in r1.json()["matches"]] == ["red"]
    nir = client.post(
        "/v1/recognize", files=[shot2.part("probe")], data={**known_pose_fields(shot2), "spectrum": "nir"}
    )
    assert nir.status_code == 404 and "nir" in nir.json()["detail"]


@pytest.mark.slow
def test_recognition_never_mixes_spectra(client, shot):
    nir_shot = render_shot(spectrum="nir", seed=5)
    vis = client.post("/v1/galleries", json={"name": "vis"}).json()
    nir = client.post("/v1/galleries", json={"name": "nir", "spectrum": "nir"}).json()
    assert (
        client.post(f"/v1/galleries/{vis['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).status_code
        == 201
    )
    r = client.post(f"/v1/galleries/{nir['id']}/images", files=[nir_shot.part()], data=known_pose_fields(nir_shot))
    assert r.status_code == 201 and len(r.json()["images"][0]["fit"]["albedo"]) == 1
    for spectrum, name in (("visible", "vis"), ("nir", "nir")):
        r = client.post(
            "/v1/recognize", files=[shot.part("probe")], data={**known_pose_fields(shot), "spectrum": spectrum}
        )
        assert r.status_code == 200, r.text
        assert [m["gallery_name"] for m in r.json()["matches"]] == [name] and r.json()["compared"] == 1


@pytest.mark.slow
def test_searched_fits_compare_under_every_car_template(client_factory, shot, shot2):
    """Without a caller's pose both sides get template views (engine.matching.template_views):
    the answer's nmd blends in the shared-template distance by ``shared_weight``,
    ``own_template_nmd`` is the old one, and an enrolled image's views are stored and used by
    recognition. Off by setting: one fit each."""
    fields = {"spectrum": "visible", "reference_bbox": _box(shot), "target_bbox": _box(shot2)}
    on = client_factory()
    a = on.post("/v1/match", files=[shot.part("reference"), shot2.part("target")], data=fields).json()
    assert a["template_views"] is True
    assert (
        set(a["reference"]["template_views"])
        == set(a["target"]["template_views"])
        == {"compact", "sedan", "suv", "pickup"}
    )
    assert a["nmd"] is not None and a["own_template_nmd"] is not None and 0 <= a["shared_weight"] <= 1
    if a["shared_weight"] == 0:  # both templates clear (our renders): the paper's comparison
        assert a["nmd"] == pytest.approx(a["own_template_nmd"])
    assert a["reference"]["timings_ms"]["views"] > 0
    g = on.post("/v1/galleries", json={"name": "red"}).json()
    r = on.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data={"bbox": _box(shot)})
    assert r.status_code == 201, r.text
    assert set(r.json()["images"][0]["fit"]["template_views"]) == {"compact", "sedan", "suv", "pickup"}
    rec = on.post("/v1/recognize", files=[shot2.part("probe")], data={"bbox": _box(shot2)}).json()
    assert rec["matches"][0]["nmd"] == pytest.approx(a["nmd"], rel=1e-3)  # the same pair, shared

    off = client_factory(template_views=False)
    b = off.post("/v1/match", files=[shot.part("reference"), shot2.part("target")], data=fields).json()
    assert b["template_views"] is False and b["reference"]["template_views"] == {}
    assert b["nmd"] == b["own_template_nmd"]
    assert "views" not in b["reference"]["timings_ms"]


def _box(s) -> str:
    ys, xs = np.nonzero(np.abs(s.image - s.image[0, 0]).sum(-1) > 0.1)
    return f"{xs.min()},{ys.min()},{xs.max() - xs.min() + 1},{ys.max() - ys.min() + 1}"


@pytest.mark.slow
def test_a_probe_gets_no_views_when_no_enrolled_image_has_them(client, shot, shot2):
    """Enrolled with the caller's pose (no views): recognizing a searched probe skips its views."""
    g = client.post("/v1/galleries", json={"name": "known"}).json()
    assert (
        client.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).status_code
        == 201
    )
    body = client.post("/v1/recognize", files=[shot2.part("probe")], data={"bbox": _box(shot2)}).json()
    assert body["probe"]["template_views"] == {} and "views" not in body["probe"]["timings_ms"]
    assert body["matches"][0]["gallery_name"] == "known"
