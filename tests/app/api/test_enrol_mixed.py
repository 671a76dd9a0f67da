"""Enrolment of a mixed batch: the readable images are enrolled and the unreadable ones listed
in ``refused`` with their reasons (one good file: 201; several: a job); all unreadable stays a
400 sentence. One box per image, a blank one meaning none, reaches each image's fit."""

from __future__ import annotations

import cv2
import numpy as np

from tests.app.api.test_jobs import wait_job
from tests.app.conftest import known_pose_fields

BAD = ("image", ("notes.png", b"this is not an image", "image/png"))


def _gallery(client, name="mixed"):
    return client.post("/v1/galleries", json={"name": name, "spectrum": "visible"}).json()["id"]


def test_one_good_one_bad_enrols_the_good(client, shot):
    gid = _gallery(client)
    r = client.post(
        f"/v1/galleries/{gid}/images", files=[shot.part(filename="good.png"), BAD], data=known_pose_fields(shot)
    )
    assert r.status_code == 201, r.text
    body = r.json()
    assert len(body["images"]) == 1
    assert body["refused"] == [{"index": 1, "filename": "notes.png", "detail": body["refused"][0]["detail"]}]
    assert "not a PNG, JPEG, WebP or BMP image" in body["refused"][0]["detail"]
    assert client.get(f"/v1/galleries/{gid}").json()["image_count"] == 1


def test_only_bad_files_are_still_a_400(client):
    gid = _gallery(client)
    r = client.post(f"/v1/galleries/{gid}/images", files=[BAD, BAD])
    assert r.status_code == 400 and "not a PNG, JPEG, WebP or BMP image" in r.json()["detail"]


def test_per_image_boxes_reach_the_fits_in_a_mixed_job(client, shot, shot2):
    gid = _gallery(client)
    files = [shot.part(filename="a.png"), BAD, shot.part(filename="b.png")]
    box = "40,50,150,90"
    r = client.post(
        f"/v1/galleries/{gid}/images", files=files, data={**known_pose_fields(shot), "bbox": [box, "1,1,30,30", ""]}
    )
    assert r.status_code == 202, r.text
    assert [x["filename"] for x in r.json()["refused"]] == ["notes.png"]
    job = wait_job(client, r.json()["job"])
    assert job["state"] == "done" and job["total"] == 2, job
    imgs = {i["filename"]: i["fit"] for i in client.get(f"/v1/galleries/{gid}/images").json()}
    assert imgs["a.png"]["bbox"] == [40.0, 50.0, 150.0, 90.0]
    assert imgs["b.png"]["bbox"] != imgs["a.png"]["bbox"]  # its box was blank: none given


def test_an_enrolled_image_has_its_overlay(client, shot):
    gid = _gallery(client, "overlay")
    r = client.post(f"/v1/galleries/{gid}/images", files=[shot.part()], data=known_pose_fields(shot))
    image_id = r.json()["images"][0]["id"]
    o = client.get(f"/v1/images/{image_id}/overlay.png")
    assert o.status_code == 200 and o.headers["content-type"] == "image/png" and o.content[:4] == b"\x89PNG"
    pic = cv2.imdecode(np.frombuffer(o.content, np.uint8), cv2.IMREAD_COLOR)
    assert pic.shape[:2] == (192, 256)  # the shot's size (under the 480 px cap)
    green = (pic[..., 1] > 200) & (pic[..., 0] < 80) & (pic[..., 2] < 80)
    assert green.sum() > 100  # the template's edges
    assert client.get(f"/v1/images/{'0' * 32}/overlay.png").status_code == 404
