"""Recognition speed of the service, measured side by side in one run (target: ranking a fitted
probe against 1,000 enrolled images <= 1 s).

    .venv/bin/python -m bench.bench_service [--enrolled 1000] [--distinct 20] [--repeat 5]

Setup: ``--distinct`` synthetic vehicles (the five templates, several colours, poses and lights)
are fitted with their known model and pose and enrolled through the service's own storage;
their stored fits are then enrolled again until the database holds ``--enrolled`` images
(ranking cost does not depend on whether two fits happen to be equal). The probe is a new view
of one of them, fitted once.

Tables (medians over ``--repeat``):
  1. ranking after the probe is fitted: cold (fits read from the database and deserialised,
     then ranked) against warm (fits in the in-process cache), with the share spent loading;
  2. batched ``nmd_against_many`` against a ``match_fits`` loop over the same fits (a sample,
     scaled to ``--enrolled``);
  3. the whole ``POST /v1/recognize`` (probe fit with known pose + ranking + top-5 previews),
     warm cache, through the ASGI app.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from app.core.config import Settings
from app.db.models import Gallery, Image
from app.services.container import Services
from app.services.enrollment import enrolled_ids
from app.services.matching import load_fits, rank
from bench.common import median_ms, parser, run, table, timed
from tests.app.conftest import render_shot

COLOURS = [(0.7, 0.12, 0.1), (0.12, 0.25, 0.7), (0.8, 0.8, 0.78), (0.15, 0.15, 0.16), (0.2, 0.55, 0.25)]
MODELS = ["compact", "sedan", "pickup", "suv", "truck"]


def build(services: Services, n_enrolled: int, n_distinct: int) -> None:
    from app.services.enrollment import enroll_one
    from app.services.fitting import FitOptions
    from app.services.uploads import check_upload

    rng = np.random.default_rng(0)
    with services.sessions.begin() as s:
        galleries = [Gallery(name=f"vehicle {i:04d}", spectrum="visible") for i in range(n_distinct)]
        s.add_all(galleries)
    ids = [g.id for g in galleries]
    for i, gid in enumerate(ids):
        shot = render_shot(
            MODELS[i % 5],
            azimuth=float(rng.uniform(0, 360)),
            elevation=float(rng.uniform(5, 25)),
            distance=float(rng.uniform(8, 12)),
            albedo=COLOURS[(i // 5) % 5],
            light=tuple(rng.normal(size=3) * [0.5, 0.3, 0.2] + [0, -0.6, -0.7]),
            size=(320, 240),
            seed=i,
        )
        enroll_one(
            services,
            gid,
            check_upload(shot.png, f"{i}.png", services.settings.max_pixels),
            FitOptions("visible", None, None, shot.model, shot.pose_json),
        )
    with services.sessions() as s:
        seeds = s.query(Image).all()
        blobs = [(im.gallery_id, im, im.fit_blob, im.evidence) for im in seeds]
    # Copies of the stored fits (in new galleries) up to n_enrolled images.
    with services.sessions.begin() as s:
        for k in range(n_enrolled - n_distinct):
            gid, im, blob, evidence = blobs[k % len(blobs)]
            g = Gallery(name=f"copy {k:05d}", spectrum="visible")
            s.add(g)
            s.flush()
            s.add(
                Image(
                    gallery_id=g.id,
                    spectrum="visible",
                    filename=im.filename,
                    media_type=im.media_type,
                    sha256=im.sha256,
                    width=im.width,
                    height=im.height,
                    fit_json=im.fit_json,
                    fit_blob=blob,
                    evidence=evidence,  # stored at enrolment (app.services.evidence)
                    original=b"-",
                    thumbnail=b"-",
                )
            )


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--enrolled", type=int, default=1000)
    ap.add_argument("--distinct", type=int, default=20)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--loop-sample", type=int, default=40, help="match_fits calls timed for table 2")
    args = ap.parse_args()

    from engine.matching.fit import fit_image
    from engine.matching.match import match_fits

    with tempfile.TemporaryDirectory(prefix="vmatch-bench-") as tmp:
        settings = Settings(data_dir=Path(tmp), database_url=None, api_key=None)
        services = Services.start(settings)
        t0 = time.perf_counter()
        build(services, args.enrolled, args.distinct)
        print(
            f"setup: {args.distinct} fitted + {args.enrolled - args.distinct} copies enrolled "
            f"in {time.perf_counter() - t0:.1f} s"
        )

        probe_shot = render_shot("sedan", azimuth=70, elevation=15, albedo=COLOURS[0], size=(320, 240), seed=99)
        probe = fit_image(probe_shot.image, "visible", model="sedan", pose=probe_shot.pose_json)
        with services.sessions() as s:
            cands = enrolled_ids(s, "visible")
        ids = [c[0] for c in cands]
        blob_sizes = []
        with services.sessions() as s:
            for (b,) in s.query(Image.fit_blob).limit(20):
                blob_sizes.append(len(b))

        def cold():
            services.fit_cache.clear()
            t = time.perf_counter()
            fits = services.fit_cache.get_many(ids, lambda m: load_fits(services, m))
            t_load = time.perf_counter() - t
            ranked = rank(probe, cands, fits, settings=services.settings)
            return t_load, ranked

        def warm():
            fits = services.fit_cache.get_many(ids, lambda m: load_fits(services, m))
            return rank(probe, cands, fits, settings=services.settings)

        def warm_nmd_only():  # the paper's ranking (lowest NMD), side by side
            fits = services.fit_cache.get_many(ids, lambda m: load_fits(services, m))
            return rank(probe, cands, fits)

        (load_s, ranked_cold), cold_ms = timed(cold, args.repeat)

        def after_preload():  # what the first recognition after a restart costs
            services.fit_cache.clear()
            services.preload_fits()
            t = time.perf_counter()
            warm()
            return 1e3 * (time.perf_counter() - t)

        first_ms, preload_ms = timed(after_preload, max(1, args.repeat // 2))
        ranked_warm, warm_ms = timed(warm, args.repeat)
        _, warm_nmd_ms = timed(warm_nmd_only, args.repeat)
        assert [m["gallery_id"] for m in ranked_cold] == [m["gallery_id"] for m in ranked_warm]
        table(
            f"1. ranking a fitted probe against {len(ids)} enrolled images (median of {args.repeat})",
            ["path", "ms", "vs 1 s target"],
            [
                ["cold: load + Fit.loads + rank", f"{cold_ms:.0f}", f"{cold_ms / 1000:.2f}x"],
                ["  of which load + Fit.loads", f"{1e3 * load_s:.0f}", ""],
                ["preload at start (background)", f"{preload_ms - first_ms:.0f}", ""],
                ["first ranking after preload", f"{first_ms:.0f}", f"{first_ms / 1000:.2f}x"],
                ["warm: cached fits + rank (all the evidence)", f"{warm_ms:.0f}", f"{warm_ms / 1000:.2f}x"],
                ["warm: cached fits + rank by NMD only", f"{warm_nmd_ms:.0f}", f"{warm_nmd_ms / 1000:.2f}x"],
            ],
        )
        one = services.fit_cache.get_many(ids[:1], lambda m: load_fits(services, m))[0]
        mem = sum(v.nbytes for v in vars(one).values() if isinstance(v, np.ndarray))
        print(
            f"   in memory: {mem / 1e6:.2f} MB of arrays per fit; "
            f"stored fit size: median {statistics.median(blob_sizes) / 1e3:.0f} kB; "
            f"best match: {ranked_warm[0]['gallery_name']} (NMD {ranked_warm[0]['nmd']:.3f})"
        )

        fits = services.fit_cache.get_many(ids, lambda m: load_fits(services, m))
        sample = fits[: args.loop_sample]
        loop_ms = median_ms(lambda: [match_fits(f, probe) for f in sample], max(1, args.repeat // 2))
        loop_scaled = loop_ms * len(ids) / len(sample)
        from engine.matching.match import nmd_against_many

        batch_ms = median_ms(lambda: nmd_against_many(probe, fits), args.repeat)
        table(
            f"2. NMD of the probe against {len(ids)} fits",
            ["method", "ms", "ratio"],
            [
                ["nmd_against_many (batched)", f"{batch_ms:.0f}", "1.0x"],
                [
                    f"match_fits loop (scaled from {len(sample)})",
                    f"{loop_scaled:.0f}",
                    f"{loop_scaled / max(batch_ms, 1e-9):.1f}x slower",
                ],
            ],
        )

        services.close()
        from fastapi.testclient import TestClient

        from app.main import create_app

        with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
            data = {"model": "sedan", "pose": probe_shot.pose_json, "top_k": "5"}
            files = {"probe": ("probe.png", probe_shot.png, "image/png")}
            cache = client.app.state.services.fit_cache
            t_end = time.monotonic() + 120
            while len(cache) < len(ids) and time.monotonic() < t_end:  # the start-up preload
                time.sleep(0.1)
            client.post("/v1/recognize", files=files, data=data)  # the probe's template views

            def call():
                r = client.post("/v1/recognize", files=files, data=data)
                assert r.status_code == 200, r.text
                return r.json()

            body, api_ms = timed(call, args.repeat)
        t = body["timings_ms"]
        table(
            "3. POST /v1/recognize, warm cache (probe fit with known pose, top-5 relit previews)",
            ["part", "ms"],
            [
                ["whole request (median)", f"{api_ms:.0f}"],
                ["last call: probe fit", f"{t['probe_fit']:.0f}"],
                ["last call: load (cache)", f"{t['load']:.0f}"],
                ["last call: rank", f"{t['rank']:.0f}"],
                ["last call: previews", f"{t['previews']:.0f}"],
            ],
        )
        print(
            json.dumps(
                {
                    "enrolled": len(ids),
                    "rank_cold_ms": round(cold_ms),
                    "rank_warm_ms": round(warm_ms),
                    "batched_ms": round(batch_ms),
                    "loop_scaled_ms": round(loop_scaled),
                    "recognize_request_ms": round(api_ms),
                }
            )
        )


if __name__ == "__main__":
    run(main)
