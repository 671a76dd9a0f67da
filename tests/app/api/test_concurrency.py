"""16 concurrent match and enroll requests against a real uvicorn server all succeed when the
fit gate's queue holds them (the engine's render thread serialises the GL work; SQLite WAL
serialises the writes); tests/app/services/test_fit_gate.py covers the 503 past the queue."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest

from tests.app.conftest import known_pose_fields
from tests.app.live import ThreadServer


@pytest.mark.slow
def test_sixteen_concurrent_match_and_enroll_requests(settings_factory, shot, shot2):
    from app.main import create_app

    with ThreadServer(create_app(settings_factory(fit_queue_depth=16))) as srv:
        gid = httpx.post(f"{srv.url}/v1/galleries", json={"name": "busy"}).json()["id"]

        def match(i):
            return httpx.post(
                f"{srv.url}/v1/match",
                files=[shot.part("reference"), shot2.part("target")],
                data={**known_pose_fields(shot, "reference_"), **known_pose_fields(shot2, "target_")},
                timeout=120,
            )

        def enroll(i):
            return httpx.post(
                f"{srv.url}/v1/galleries/{gid}/images",
                files=[shot.part(filename=f"{i}.png")],
                data=known_pose_fields(shot),
                timeout=120,
            )

        with ThreadPoolExecutor(16) as pool:
            futures = [pool.submit(match if i % 2 else enroll, i) for i in range(16)]
            answers = [f.result() for f in futures]
        codes = [r.status_code for r in answers]
        assert codes == [200 if i % 2 else 201 for i in range(16)], [r.text[:200] for r in answers]
        nmds = {round(r.json()["nmd"], 9) for i, r in enumerate(answers) if i % 2}
        assert len(nmds) == 1  # the same pair gives the same NMD whatever else runs
        g = httpx.get(f"{srv.url}/v1/galleries/{gid}").json()
        assert g["image_count"] == 8
        assert httpx.get(f"{srv.url}/healthz").status_code == 200
