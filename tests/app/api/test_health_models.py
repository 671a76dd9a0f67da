"""Smoke: health, models, the viewer page and the OpenAPI document."""

from __future__ import annotations


def test_healthz_names_the_gl_renderer(client):
    r = client.get("/healthz")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and body["version"]
    from engine.render.renderer import get_renderer

    assert body["renderer"] == get_renderer().gl_renderer


def test_models_lists_the_five_templates(client):
    r = client.get("/v1/models")
    assert r.status_code == 200
    rows = r.json()
    from engine.templates.registry import list_templates

    assert rows == [t.describe() for t in list_templates()]
    assert {"compact", "sedan", "pickup", "suv", "truck"} <= {m["category"] for m in rows}
    assert all(len(m["dimensions_m"]) == 3 and m["triangles"] > 0 for m in rows)


def test_viewer_and_docs_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and "text/html" in page.headers["content-type"]
    assert "vmatch" in page.text
    assert client.get("/static/app.js").status_code == 200
    spec = client.get("/openapi.json").json()
    assert {
        "/healthz",
        "/v1/fit",
        "/v1/match",
        "/v1/galleries",
        "/v1/recognize",
        "/v1/jobs/{job_id}",
        "/previews/{name}.png",
        "/v1/images/{image_id}/thumbnail.png",
    } <= set(spec["paths"])
    # Every 422 is documented as the sentence we really send.
    enroll = spec["paths"]["/v1/galleries/{gallery_id}/images"]["post"]
    assert enroll["responses"]["422"]["content"]["application/json"]["schema"]["$ref"].endswith("/ErrorOut")
    assert "ApiKey" in spec["components"]["securitySchemes"]
    assert client.get("/docs").status_code == 200
