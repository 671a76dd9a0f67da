"""Decisions in the API: p_same and decision on /v1/match, open_set on /v1/recognize, and
/v1/calibrations (upload, reset, refusing bad calibrations while keeping the one in force)."""

from __future__ import annotations

import json

import pytest

from engine.decision.calibration import Calibration, MethodCalibration, default_calibration
from tests.app.conftest import known_pose_fields, render_shot

SHARP = Calibration(
    "visible",
    {m: MethodCalibration(-8.0, -4.0) for m in ("full", "uniform_albedo", "average_texture", "no_illumination")},
    0.9,
    0.1,
    "2026-01-01T00:00:00Z",
    {"data": "a test folder"},
).to_json()


def _match(client, a, b):
    r = client.post(
        "/v1/match",
        files=[a.part("reference"), b.part("target")],
        data={**known_pose_fields(a, "reference_"), **known_pose_fields(b, "target_")},
    )
    assert r.status_code == 200, r.text
    return r.json()


# --------------------------------------------------------------------------- smoke


def test_the_packaged_calibrations_are_in_force_at_start(client):
    r = client.get("/v1/calibrations")
    assert r.status_code == 200
    body = r.json()
    for spectrum in ("visible", "nir"):
        assert body[spectrum]["origin"] == "default"
        assert body[spectrum]["calibration"] == default_calibration(spectrum).to_json()
    assert body["problems"] == []
    assert client.get("/v1/calibrations/nir").json()["calibration"]["spectrum"] == "nir"


def test_match_answers_a_decision_next_to_the_nmd(client, shot, shot2):
    m = _match(client, shot, shot2)
    assert m["decision"] in ("same", "different", "unsure") and 0 <= m["p_same"] <= 1
    assert m["calibration"]["spectrum"] == "visible"
    cal = default_calibration("visible")
    # The NMD calibration's own answer rides along; the full method decides by all the evidence.
    assert m["evidence"]["nmd_only"] == cal.answer(m["nmd"], m["reference"]["confidence"], m["target"]["confidence"])
    assert set(m["residuals"]["regions"]) >= {"body", "roof", "bonnet_boot", "sides"}
    png = client.get(m["previews"]["residual"])
    assert png.status_code == 200 and png.headers["content-type"] == "image/png"


# --------------------------------------------------------------------------- feature


@pytest.mark.slow
def test_an_uploaded_calibration_is_in_force_and_survives_a_restart(client_factory, shot, shot2):
    other = render_shot(azimuth=60.0, elevation=15.0, light=(-0.4, -0.5, -0.75), albedo=(0.15, 0.35, 0.75), seed=1)
    c = client_factory()
    r = c.put("/v1/calibrations/visible", json=SHARP)
    assert r.status_code == 200, r.text
    assert r.json()["origin"] == "uploaded" and r.json()["calibration"]["source"]["data"] == "a test folder"
    same, diff = _match(c, shot, shot2), _match(c, shot, other)
    same, diff = same["evidence"]["nmd_only"], diff["evidence"]["nmd_only"]  # what the calibration decides
    assert same["decision"] == "same" and same["p_same"] > 0.9
    assert diff["decision"] == "different" and diff["p_same"] < 0.1
    assert _match(c, shot, shot2)["calibration"]["data"] == "a test folder"
    c.__exit__(None, None, None)
    again = client_factory()  # same data folder: the upload is stored
    assert again.get("/v1/calibrations/visible").json()["origin"] == "uploaded"
    assert again.get("/v1/calibrations/nir").json()["origin"] == "default"
    r = again.delete("/v1/calibrations/visible")
    assert r.status_code == 200 and r.json()["origin"] == "default"
    assert again.get("/v1/calibrations/visible").json()["calibration"] == default_calibration("visible").to_json()


def test_recognize_says_not_enrolled_when_even_the_best_gallery_is_no_match(client, shot, shot2):
    assert client.put("/v1/calibrations/visible", json=SHARP).status_code == 200
    blue = render_shot(azimuth=40.0, albedo=(0.1, 0.25, 0.7), light=(0.5, -0.5, -0.7), seed=3)
    g = client.post("/v1/galleries", json={"name": "blue"}).json()
    assert (
        client.post(f"/v1/galleries/{g['id']}/images", files=[blue.part()], data=known_pose_fields(blue)).status_code
        == 201
    )
    r = client.post("/v1/recognize", files=[shot2.part("probe")], data=known_pose_fields(shot2))
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["open_set"]["enrolled"] is False and body["open_set"]["decision"] == "different"
    assert [m["gallery_name"] for m in body["matches"]] == ["blue"]  # the ranked list is still there
    assert body["matches"][0]["p_same"] == body["open_set"]["p_same"]
    red = client.post("/v1/galleries", json={"name": "red"}).json()
    assert (
        client.post(f"/v1/galleries/{red['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).status_code
        == 201
    )
    body = client.post("/v1/recognize", files=[shot2.part("probe")], data=known_pose_fields(shot2)).json()
    assert body["open_set"]["enrolled"] is True and body["open_set"]["gallery_name"] == "red"
    assert body["matches"][0]["decision"] == "same"


def test_a_calibration_file_setting_is_used(client_factory, tmp_path):
    path = tmp_path / "cal.json"
    path.write_text(json.dumps(SHARP))
    c = client_factory(calibration_file=path)
    body = c.get("/v1/calibrations").json()
    assert body["visible"]["origin"] == f"file {path}" and body["problems"] == []


# --------------------------------------------------------------------------- exception


@pytest.mark.parametrize(
    "bad, words",
    [
        ({**SHARP, "spectrum": "nir"}, "made for nir images, not visible"),
        ({**SHARP, "methods": {"full": {"a": 1.0, "b": 3.0}}}, "'b' must be <= 0"),
        ({**SHARP, "thresholds": {"same": 0.1, "different": 0.9}}, "below"),
    ],
)
def test_a_bad_upload_is_refused_and_the_calibration_in_force_stays(client, bad, words):
    before = client.get("/v1/calibrations/visible").json()
    r = client.put("/v1/calibrations/visible", json=bad)
    assert r.status_code == 400 and words in r.json()["detail"], r.text
    assert client.get("/v1/calibrations/visible").json() == before


def test_malformed_bodies_are_refused(client):
    r = client.put("/v1/calibrations/visible", content=b"{not json", headers={"Content-Type": "application/json"})
    assert r.status_code in (400, 422) and isinstance(r.json()["detail"], str)
    r = client.put("/v1/calibrations/visible", json={"methods": {}})
    assert r.status_code == 422 and "spectrum" in r.json()["detail"]
    assert client.put("/v1/calibrations/uv", json=SHARP).status_code == 422
    assert client.get("/v1/calibrations/visible").json()["origin"] == "default"


@pytest.mark.parametrize(
    "content, words",
    [(None, "not found"), ("{oops", "not valid JSON"), (json.dumps({**SHARP, "spectrum": "nir"}), "made for nir")],
)
def test_a_bad_calibration_file_keeps_the_default_and_says_why(client_factory, tmp_path, content, words):
    path = tmp_path / "cal.json"
    if content is not None:
        path.write_text(content)
    c = client_factory(calibration_file=path)
    body = c.get("/v1/calibrations").json()
    assert body["visible"]["origin"] == "default"
    assert len(body["problems"]) == 1 and words in body["problems"][0]


def test_calibration_uploads_need_the_api_key(client_factory):
    c = client_factory(api_key="s3cret")
    assert c.put("/v1/calibrations/visible", json=SHARP).status_code == 401
    assert c.delete("/v1/calibrations/visible").status_code == 401
    assert c.put("/v1/calibrations/visible", json=SHARP, headers={"X-API-Key": "s3cret"}).status_code == 200
