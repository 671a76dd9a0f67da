"""POST /v1/fit and the previews it writes (known model + pose, so no pose search runs)."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tests.app.conftest import known_pose_fields, render_shot


def test_fit_returns_contract_fields_and_previews(client, shot):
    r = client.post("/v1/fit", files=[shot.part()], data=known_pose_fields(shot))
    assert r.status_code == 200, r.text
    body = r.json()
    assert {
        "model",
        "model_scores",
        "pose",
        "intrinsics",
        "chamfer_px",
        "albedo",
        "sh",
        "spectrum",
        "bbox",
        "timings_ms",
        "previews",
        "category",
        "shape",
        "confidence",
    } <= set(body)
    assert body["category"] == "sedan" and body["confidence"] == 1.0  # the caller's pose
    assert body["intrinsics"] == {"fx": 1.2 * 256, "fy": 1.2 * 256, "cx": 127.5, "cy": 95.5}
    assert set(body["timings_ms"]) >= {"model_selection", "pose", "albedo", "lighting", "total"}
    for kind in ("overlay", "rerendered"):
        url = body["previews"][kind]
        assert url.startswith("/previews/") and url.endswith(f"-{kind}.png")
        png = client.get(url)
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        img = cv2.imdecode(np.frombuffer(png.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (192, 256, 3)
    # The re-rendered preview is close to the photo inside the vehicle (same model, pose, light).
    rer = (
        cv2.imdecode(np.frombuffer(client.get(body["previews"]["rerendered"]).content, np.uint8), cv2.IMREAD_COLOR)[
            ..., ::-1
        ]
        / 255.0
    )
    diff = np.abs(rer - shot.image).mean()
    assert diff < 0.03, diff


def test_fit_nir_has_one_channel(client):
    s = render_shot(spectrum="nir", size=(200, 150))
    r = client.post("/v1/fit", files=[s.part()], data={"spectrum": "nir", **known_pose_fields(s)})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["spectrum"] == "nir" and len(body["albedo"]) == 1 and len(body["sh"]) == 1


def test_fit_with_user_intrinsics(client, shot):
    r = client.post(
        "/v1/fit", files=[shot.part()], data={**known_pose_fields(shot), "intrinsics": "307.2,307.2,127.5,95.5"}
    )
    assert r.status_code == 200 and r.json()["intrinsics"]["fx"] == 307.2
    r = client.post("/v1/fit", files=[shot.part()], data={**known_pose_fields(shot), "intrinsics": "1,2"})
    assert r.status_code == 400 and "intrinsics" in r.json()["detail"].lower()


def test_fit_bad_pose_is_a_sentence(client, shot):
    for pose in ("{not json", '{"R": [[1,0,0]], "t": [0,0,1]}', '{"R": [[1,0,0],[0,1,0],[0,0,1]], "t": [0,0,-5]}'):
        r = client.post("/v1/fit", files=[shot.part()], data={"model": "sedan", "pose": pose})
        assert r.status_code == 400, r.text
        assert "pose" in r.json()["detail"].lower()


@pytest.mark.slow
def test_previews_of_a_large_image_are_drawn_at_most_1280_wide(client):
    big = render_shot(size=(1600, 1200), distance=7.0)
    r = client.post("/v1/fit", files=[big.part()], data=known_pose_fields(big))
    assert r.status_code == 200, r.text
    assert r.json()["intrinsics"]["cx"] == 799.5  # the fit itself is in full-size pixels
    for kind in ("overlay", "rerendered"):
        png = client.get(r.json()["previews"][kind]).content
        img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (960, 1280, 3)
        assert (img[..., 1] > 200).sum() > 200 if kind == "overlay" else img.mean() > 10


@pytest.mark.slow
def test_grey_alpha_16bit_and_other_formats_are_accepted(client, shot):
    bgr = np.ascontiguousarray(shot.image[..., ::-1])
    variants = {
        "rgba.png": cv2.imencode(
            ".png", np.dstack([np.rint(bgr * 255).astype(np.uint8), np.full(bgr.shape[:2], 255, np.uint8)])
        )[1],
        "rgb16.png": cv2.imencode(".png", np.rint(bgr * 65535).astype(np.uint16))[1],
        "grey.png": cv2.imencode(".png", cv2.cvtColor(np.rint(bgr * 255).astype(np.uint8), cv2.COLOR_BGR2GRAY))[1],
        "photo.jpg": cv2.imencode(".jpg", np.rint(bgr * 255).astype(np.uint8), [cv2.IMWRITE_JPEG_QUALITY, 95])[1],
        "photo.webp": cv2.imencode(".webp", np.rint(bgr * 255).astype(np.uint8))[1],
        "photo.bmp": cv2.imencode(".bmp", np.rint(bgr * 255).astype(np.uint8))[1],
    }
    albedos = {}
    for name, buf in variants.items():
        # A misleading name and Content-Type: the type is read from the bytes.
        r = client.post(
            "/v1/fit", files={"image": (name + ".txt", buf.tobytes(), "text/plain")}, data=known_pose_fields(shot)
        )
        assert r.status_code == 200, (name, r.text)
        albedos[name] = r.json()["albedo"]
    ref = np.array(albedos["rgba.png"])
    assert np.allclose(albedos["rgb16.png"], ref, rtol=0.02)
    assert np.allclose(albedos["photo.bmp"], ref, rtol=0.02)
    assert np.allclose(albedos["photo.jpg"], ref, rtol=0.1)
    grey = np.array(albedos["grey.png"])
    assert np.ptp(grey) < 0.02 * grey.mean()  # grey repeated into RGB: no colour left


@pytest.mark.slow
def test_adapted_shape_setting_reports_the_fitted_height(client_factory):
    """VMATCH_ADAPTED_SHAPE on: a sedan drawn 1.4x its height is fitted as the sedan stretched
    so, and the answer's shape says it; off (the default): the template keeps its height."""
    from engine.core.camera import Intrinsics, look_at
    from engine.core.imageio import encode_png
    from engine.core.sh import sh_from_light
    from engine.sim.synth import render_image
    from engine.templates.registry import get_template
    from engine.templates.shape import stretched

    K = Intrinsics.default(320, 240)
    tall = stretched(get_template("sedan"), 1.4)
    s = render_image(
        tall,
        look_at(40, 12, 9.0),
        K,
        np.array([0.6, 0.2, 0.1]),
        sh_from_light(np.array([0.3, -0.6, -0.7]), [1.0] * 3, [0.3] * 3),
        background="clutter",
        noise_std=0.003,
    )
    fields = {"model": "sedan", "bbox": ",".join(str(v) for v in s.gbuf.bbox)}
    files = [("image", ("tall.png", encode_png(s.image), "image/png"))]
    on = client_factory(adapted_shape=True).post("/v1/fit", files=files, data=fields)
    assert on.status_code == 200, on.text
    shape = on.json()["shape"]
    assert shape["params"]["height_scale"] == 1.4
    assert shape["dimensions_m"][2] == round(1.4 * get_template("sedan").dimensions_m[2], 3)
    off = client_factory().post("/v1/fit", files=files, data=fields)
    assert off.status_code == 200 and off.json()["shape"]["params"]["height_scale"] == 1.0
