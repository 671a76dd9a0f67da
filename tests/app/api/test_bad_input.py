"""Exceptions: every bad input answers 4xx with a sentence, never a 5xx; limits; API key."""

from __future__ import annotations

import pytest

from tests.app.conftest import known_pose_fields
from tests.app.images import encoded, png_bomb


def _sentence(r) -> str:
    detail = r.json()["detail"]
    assert isinstance(detail, str) and len(detail) > 8 and detail[0].isupper(), detail
    return detail


BAD_IMAGES = {
    "zero-byte": (b"", "empty"),
    "text-as-png": (b"Hello! I am plain text with a .png name.", "not a PNG, JPEG, WebP or BMP"),
    "truncated-png": (encoded(".png", 120, 90)[:300], "truncated"),
    "truncated-jpeg": (encoded(".jpg", 120, 90)[:400], "truncated"),
    "one-pixel": (encoded(".png", 1, 1), "1x1 pixels"),
    "bomb": (png_bomb(20000), "400.0 MP"),
    "strip": (encoded(".png", 9000, 40), "at most 8192 pixels on a side"),
}


@pytest.mark.parametrize("case", sorted(BAD_IMAGES))
def test_bad_images_answer_400_on_every_image_endpoint(client, case):
    data, words = BAD_IMAGES[case]
    g = client.post("/v1/galleries", json={"name": "g", "spectrum": "visible"}).json()
    calls = [
        ("/v1/fit", {"image": ("x.png", data, "image/png")}),
        ("/v1/match", {"reference": ("x.png", data, "image/png"), "target": ("y.png", data, "image/png")}),
        (f"/v1/galleries/{g['id']}/images", {"image": ("x.png", data, "image/png")}),
        ("/v1/recognize", {"probe": ("x.png", data, "image/png")}),
    ]
    for url, files in calls:
        r = client.post(url, files=files)
        assert r.status_code == 400, (url, r.status_code, r.text)
        assert words in _sentence(r), (url, r.json())
    assert client.get("/healthz").status_code == 200  # still up


@pytest.mark.slow
def test_missing_parts_and_bad_fields_are_422(client, shot):
    r = client.post("/v1/fit", data={"spectrum": "visible"})
    assert r.status_code == 422 and "image" in _sentence(r)
    r = client.post("/v1/fit", files=[shot.part()], data={"spectrum": "infrared"})
    assert r.status_code == 422 and "spectrum" in _sentence(r)
    r = client.post("/v1/recognize", files=[shot.part("probe")], data={"top_k": "0"})
    assert r.status_code == 422 and "top_k" in _sentence(r)


def test_unknown_ids_are_404(client):
    missing = "0" * 32
    for url in (
        f"/v1/galleries/{missing}",
        f"/v1/galleries/{missing}/images",
        f"/v1/images/{missing}",
        f"/v1/images/{missing}/thumbnail.png",
        f"/v1/jobs/{missing}",
        "/previews/" + "a" * 32 + "-relit.png",
    ):
        r = client.get(url)
        assert r.status_code == 404, url
        _sentence(r)
    for url in (f"/v1/galleries/{missing}", f"/v1/images/{missing}"):
        assert client.delete(url).status_code == 404


def test_recognize_with_nothing_enrolled_is_404(client, shot):
    r = client.post("/v1/recognize", files=[shot.part("probe")], data=known_pose_fields(shot))
    assert r.status_code == 404 and "enroll some first" in _sentence(r)


@pytest.mark.parametrize(
    "name",
    ["..%2F..%2Fetc%2Fpasswd", "%2E%2E", "abc", "A" * 32 + "-relit", "0" * 32 + "-relit%2F..", "0" * 32 + "-RELIT"],
)
def test_preview_names_cannot_escape_the_folder(client, name):
    r = client.get(f"/previews/{name}.png")
    assert r.status_code == 404


def test_body_cap_by_content_length(client_factory, shot):
    c = client_factory(max_body_mb=0.2)  # 200 kB
    big = encoded(".bmp", 300, 250)  # 225 kB, a valid image
    assert len(big) > 200_000 > len(shot.png) + 10_000
    r = c.post("/v1/fit", files={"image": ("big.bmp", big, "image/bmp")})
    assert r.status_code == 413 and "larger than the limit of 0.2 MB" in _sentence(r)
    r = c.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 200  # below the cap: fine


@pytest.mark.slow
def test_body_cap_counts_streamed_bytes(client_factory):
    c = client_factory(max_body_mb=0.05)

    def chunks():  # no Content-Length: a chunked body
        for _ in range(20):
            yield b"x" * 10_000

    r = c.post("/v1/galleries", content=chunks(), headers={"content-type": "application/json"})
    assert r.status_code == 413 and "larger than the limit" in _sentence(r)


def test_api_key_guards_mutating_calls(client_factory, shot):
    c = client_factory(api_key="s3cret-key")
    body = {"name": "keyed", "spectrum": "visible"}
    for headers in ({}, {"X-API-Key": "wrong"}, {"X-API-Key": ""}):
        r = c.post("/v1/galleries", json=body, headers=headers)
        assert r.status_code == 401 and "X-API-Key" in _sentence(r)
    ok = c.post("/v1/galleries", json=body, headers={"X-API-Key": "s3cret-key"})
    assert ok.status_code == 201
    gid = ok.json()["id"]
    # Reads need no key; every mutating call does.
    assert c.get(f"/v1/galleries/{gid}").status_code == 200
    assert c.post(f"/v1/galleries/{gid}/images", files=[shot.part()]).status_code == 401
    assert c.delete(f"/v1/galleries/{gid}").status_code == 401
    assert c.delete(f"/v1/images/{'0' * 32}").status_code == 401
    r = c.post(
        f"/v1/galleries/{gid}/images",
        files=[shot.part()],
        data=known_pose_fields(shot),
        headers={"X-API-Key": "s3cret-key"},
    )
    assert r.status_code == 201
    assert c.delete(f"/v1/galleries/{gid}", headers={"X-API-Key": "s3cret-key"}).status_code == 204


def test_an_unexpected_error_is_a_500_sentence_and_logged(settings, monkeypatch, caplog):
    from fastapi.testclient import TestClient

    from app.main import create_app
    from app.services import galleries

    def broken(session):
        raise RuntimeError("simulated bug")

    monkeypatch.setattr(galleries, "list_galleries", broken)
    with TestClient(create_app(settings), raise_server_exceptions=False) as c:
        r = c.get("/v1/galleries")
        assert r.status_code == 500
        assert r.json() == {"detail": "The server hit an unexpected error; it is logged and the server keeps running."}
        assert "simulated bug" not in r.text
        assert c.get("/healthz").status_code == 200
    assert any("unexpected error on GET /v1/galleries" in rec.message for rec in caplog.records)
