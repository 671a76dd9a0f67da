"""Galleries CRUD, enrollment of one image (201), listing, thumbnails, deletion."""

from __future__ import annotations

import cv2
import numpy as np

from tests.app.conftest import known_pose_fields


def _create(client, name="car A", spectrum="visible"):
    r = client.post("/v1/galleries", json={"name": name, "spectrum": spectrum})
    assert r.status_code == 201, r.text
    return r.json()


def test_create_list_get_delete(client):
    g = _create(client)
    assert g["name"] == "car A" and g["spectrum"] == "visible" and g["image_count"] == 0
    assert len(g["id"]) == 32 and g["created_at"]
    _create(client, "car B", "nir")
    names = [x["name"] for x in client.get("/v1/galleries").json()]
    assert names == ["car A", "car B"]
    assert client.get(f"/v1/galleries/{g['id']}").json() == g
    assert client.delete(f"/v1/galleries/{g['id']}").status_code == 204
    r = client.get(f"/v1/galleries/{g['id']}")
    assert r.status_code == 404 and "does not exist" in r.json()["detail"]
    assert [x["name"] for x in client.get("/v1/galleries").json()] == ["car B"]


def test_duplicate_name_is_409(client):
    _create(client, "taxi")
    r = client.post("/v1/galleries", json={"name": "taxi", "spectrum": "nir"})
    assert r.status_code == 409
    assert r.json() == {"detail": "A gallery named 'taxi' already exists"}


def test_bad_gallery_bodies_are_422_sentences(client):
    for body in ({"name": ""}, {"name": "x", "spectrum": "uv"}, {"spectrum": "visible"}, {"name": "   "}):
        r = client.post("/v1/galleries", json=body)
        assert r.status_code == 422, body
        assert isinstance(r.json()["detail"], str) and r.json()["detail"].endswith(".")
    # a body that is no JSON at all is a bad request (400), as the docs say; bad fields are 422
    r = client.post("/v1/galleries", content=b"{not json", headers={"content-type": "application/json"})
    assert r.status_code == 400 and r.json()["detail"] == "The request body is not valid JSON."


def test_enroll_one_image_list_thumbnail_delete(client, shot):
    g = _create(client)
    r = client.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 201, r.text
    (img,) = r.json()["images"]
    fit = img["fit"]
    assert fit["model"] == "sedan" and fit["spectrum"] == "visible"
    assert len(fit["sh"]) == 3 and all(len(row) == 9 for row in fit["sh"])
    assert abs(fit["pose"]["azimuth_deg"] - 35.0) < 1e-6
    # Red car: the red albedo dominates.
    assert fit["albedo"][0] > 2 * fit["albedo"][1]
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 1

    listed = client.get(f"/v1/galleries/{g['id']}/images").json()
    assert [x["id"] for x in listed] == [img["id"]] and listed[0]["fit"] == fit
    assert listed[0]["width"] == 256 and listed[0]["height"] == 192

    th = client.get(listed[0]["thumbnail"])
    assert th.status_code == 200 and th.headers["content-type"] == "image/png"
    thumb = cv2.imdecode(np.frombuffer(th.content, np.uint8), cv2.IMREAD_COLOR)
    assert max(thumb.shape[:2]) == 160
    orig = client.get(f"/v1/images/{img['id']}/original")
    assert orig.content == shot.png and orig.headers["content-type"] == "image/png"

    assert client.delete(f"/v1/images/{img['id']}").status_code == 204
    assert client.get(f"/v1/images/{img['id']}").status_code == 404
    assert client.delete(f"/v1/images/{img['id']}").status_code == 404
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 0


def test_deleting_a_gallery_deletes_its_images(client, shot):
    g = _create(client)
    r = client.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot))
    image_id = r.json()["images"][0]["id"]
    assert client.delete(f"/v1/galleries/{g['id']}").status_code == 204
    assert client.get(f"/v1/images/{image_id}").status_code == 404
    assert client.get(f"/v1/images/{image_id}/thumbnail.png").status_code == 404


def test_enroll_exceptions(client, shot):
    g = _create(client, "vis")
    url = f"/v1/galleries/{g['id']}/images"
    cases = [
        ({"files": [shot.part()], "data": {"spectrum": "nir"}}, 400, "holds visible images"),
        ({"files": [("image", ("t.png", b"just text", "image/png"))]}, 400, "not a PNG, JPEG, WebP or BMP"),
        ({"files": [("image", ("e.png", b"", "image/png"))]}, 400, "empty"),
        ({"files": [shot.part()], "data": {"model": "spaceship", "pose": shot.pose_json}}, 404, "unknown model"),
        ({"files": [shot.part()], "data": {"pose": shot.pose_json}}, 400, "pose needs a model"),
        ({"files": [shot.part()], "data": {**known_pose_fields(shot), "bbox": "1,2,3"}}, 400, "bbox"),
        ({"data": {"bbox": "1,2,3,4"}}, 422, "image"),
    ]
    for kwargs, status, words in cases:
        r = client.post(url, **kwargs)
        assert r.status_code == status, (kwargs.get("data"), r.text)
        assert words.lower() in r.json()["detail"].lower(), r.json()
    r = client.post("/v1/galleries/0123456789abcdef0123456789abcdef/images", files=[shot.part()])
    assert r.status_code == 404 and "does not exist" in r.json()["detail"]
    assert client.get(f"/v1/galleries/{g['id']}").json()["image_count"] == 0
