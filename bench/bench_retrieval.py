"""Recognition at scale: two-stage (FAISS descriptor search -> re-rank) at 1k/100k/1M, with the
evidence and without, side by side.

    VMATCH_SHARED_DATA=../shared/data .venv/bin/python -m bench.bench_retrieval \\
        [--sizes 1000,100000,1000000] [--work /tmp/vmatch-scale] [--agreement-at 100000]

The gallery (bench/gallery_scale.py) grows in the service's own SQLite database through the
sizes: real fits of the Cycles and Apollo development images (known poses) under per-vehicle
colour and pattern changes, four views per vehicle, written in bulk with each image's evidence
bytes (``images.evidence``: the view's shape and detail, its paint read under the vehicle's
change). At each size, each figure twice, ``evidence`` (``VMATCH_EVIDENCE`` on, the default:
the re-rank fuses NMD, paint, shape and detail per gallery, app.services.evidence) and ``nmd``
(``VMATCH_EVIDENCE=false``: the lowest NMD), on the same probes:

  * ``search+load+rank ms``: ``app.services.matching.two_stage_rank`` for perturbed probes
    (a held-out real view of an enrolled vehicle under that vehicle's change): the index
    refreshed from the database, searched for ``VMATCH_RETRIEVAL_CANDIDATES`` (300), the
    candidates' compact fits (and evidence bytes) read joined with their image and gallery,
    re-ranked. p50/p95, and the p50 of each of the three stages. The probe's own evidence
    (paint, shape, detail of its full fit: ~0.3 s, size-independent, paid by the service in
    its rank stage on first use) is attached beforehand and reported apart (``probe evidence
    ms``, median over the base probes); add it for a service query.
  * ``with probe fit ms``: ``recognize_upload`` on the real held-out PNGs (pose search and the
    probe's evidence included, previews of the top 3). p50/p95.
  * ``own top-1``: share of probes whose top-1 gallery is the probe's own vehicle (over the
    ``--probes`` agreement probes up to ``--agreement-at``, else the latency probes). Vehicles
    copied from one base share its shape and detail and differ in paint and pattern only.
  * ``agree``: share of probes whose two-stage top-1 image is the exhaustive NMD top-1 over
    every enrolled compact fit (``engine.retrieval.rerank.score_stack``), up to
    ``--agreement-at`` images. For ``nmd`` it is the two-stage path's fidelity to exhaustive
    search; for ``evidence`` it is how often the fused evidence picks the image the NMD alone
    would pick over the whole gallery (not a fidelity: no exhaustive evidence ranking is run).
    ``recall``: the exhaustive NMD top-1 is among the candidates (the same for both).
  * disk: the database file per image, the descriptor + compact fit bytes and the evidence
    bytes per image (and what decoding ``VMATCH_RETRIEVAL_CANDIDATES`` of them costs: part of
    ``load`` with the evidence only, since app.services.retrieval attaches it only when the
    re-rank fuses it); memory: the index's bytes per image and the process's resident set.
"""

from __future__ import annotations

import os
import resource
import shutil
import time
from pathlib import Path

import numpy as np

from app.core.config import Settings
from app.services.container import Services
from app.services.fitting import FitOptions
from app.services.matching import recognize_upload, two_stage_rank
from app.services.retrieval import Retrieval, retrieval_for
from app.services.uploads import check_upload
from bench.common import parser, run
from bench.gallery_scale import Gallery, load_bases
from engine.evidence.store import evidence_from_bytes
from engine.retrieval.descriptor import query_vector
from engine.retrieval.rerank import score_stack


def pct(xs, q):
    return float(np.percentile(np.asarray(xs), q)) if len(xs) else float("nan")


def exhaustive_top1(probe, stacks) -> tuple[int, float]:
    best = (-1, np.inf)
    for model, (seqs, tex, mean) in stacks.items():
        d = score_stack(probe, model, tex, mean)
        i = int(np.argmin(d))
        if d[i] < best[1]:
            best = (int(seqs[i]), float(d[i]))
    return best


def seq_of(services, image_id: str) -> int:
    from sqlalchemy import select

    from app.db.models import FitDescriptor

    with services.sessions() as s:
        return int(s.scalar(select(FitDescriptor.seq).where(FitDescriptor.image_id == image_id)))


def main() -> None:
    ap = parser(__doc__)
    ap.add_argument("--sizes", default="1000,100000,1000000")
    ap.add_argument("--work", type=Path, default=Path("/tmp/vmatch-scale"))
    ap.add_argument("--fit-cache", type=Path, default=Path("/tmp/vmatch-scale-fits"))
    ap.add_argument("--agreement-at", type=int, default=100000, help="largest size with the exhaustive check")
    ap.add_argument("--probes", type=int, default=100, help="perturbed probes for the agreement")
    ap.add_argument("--latency-probes", type=int, default=30)
    ap.add_argument("--fit-probes", type=int, default=5, help="real uploads recognised end to end")
    ap.add_argument("--keep", action="store_true", help="keep the database afterwards")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]
    shutil.rmtree(args.work, ignore_errors=True)
    args.work.mkdir(parents=True)
    settings = Settings(
        data_dir=args.work, api_key=None, job_workers=1, preload_fits=False, fit_cache_size=0, retrieval_min_images=1
    )
    services = Services.start(settings)
    t = time.perf_counter()
    bases = load_bases(args.fit_cache)
    print(f"{len(bases)} base vehicles fitted/loaded in {time.perf_counter() - t:.1f} s", flush=True)
    gal = Gallery(args.work / "vmatch.db", bases, keep_up_to=args.agreement_at)
    rows = []
    probe_ev_ms = float(np.median([b.probe_evidence_ms for b in bases]))
    cands = settings.retrieval_candidates
    modes = (("evidence", True), ("nmd", False))
    try:
        for n in sizes:
            t = time.perf_counter()
            gal.grow(n)
            gen_s = time.perf_counter() - t
            t = time.perf_counter()
            retrieval_for(services).refresh("visible")
            refresh_s = time.perf_counter() - t
            rng = np.random.default_rng(n)
            lat_probes = [gal.probe(rng) for _ in range(args.latency_probes)]
            agree_probes = []
            if n <= args.agreement_at:
                stacks = gal.stacks()
                for _ in range(args.probes):
                    probe, v = gal.probe(rng)
                    seq, d = exhaustive_top1(probe, stacks)
                    found, _ = retrieval_for(services).candidates(
                        "visible", query_vector(probe), settings.retrieval_candidates
                    )
                    agree_probes.append((probe, v, seq, d, seq in {c.seq for c in found}))
            per_mode = {}
            for mode, on in modes:
                settings.evidence = on
                lat, stage = [], {"search": [], "load": [], "rank": []}
                own_lat = 0
                for probe, v in lat_probes:
                    t = time.perf_counter()
                    ranked, _, ms = two_stage_rank(services, probe)
                    lat.append(1e3 * (time.perf_counter() - t))
                    for k in stage:
                        stage[k].append(ms[k])
                    own_lat += ranked[0]["gallery_name"] == f"bench-{v}"
                full = []
                for b in bases[: args.fit_probes]:
                    up = check_upload(b.probe_file.read_bytes(), b.probe_file.name, settings.max_pixels)
                    t = time.perf_counter()
                    recognize_upload(services, up, FitOptions("visible", None, b.probe_intrinsics), 3)
                    full.append(1e3 * (time.perf_counter() - t))
                agree = recall = None
                own = own_lat / len(lat_probes)
                if agree_probes:
                    ok = hit = mine = 0
                    for probe, v, seq, d, found in agree_probes:
                        ranked, _, _ = two_stage_rank(services, probe)
                        hit += found
                        mine += ranked[0]["gallery_name"] == f"bench-{v}"
                        top_nmd = ranked[0]["nmd"]
                        ok += seq_of(services, ranked[0]["image_id"]) == seq or (
                            top_nmd is not None and abs(top_nmd - d) < 1e-9
                        )
                    agree, recall, own = ok / len(agree_probes), hit / len(agree_probes), mine / len(agree_probes)
                per_mode[mode] = (lat, stage, full, agree, recall, own)
            settings.evidence = True
            cold = Retrieval(services.sessions)
            t = time.perf_counter()
            cold.refresh("visible")
            cold_s = time.perf_counter() - t
            index = retrieval_for(services).refresh("visible")
            db_bytes = sum(p.stat().st_size for p in args.work.glob("vmatch.db*"))
            import sqlite3

            con = sqlite3.connect(args.work / "vmatch.db")
            dv, dc = con.execute("SELECT avg(length(vector)), avg(length(compact)) FROM fit_descriptors").fetchone()
            (de,) = con.execute("SELECT avg(length(evidence)) FROM images").fetchone()
            blobs = [b for (b,) in con.execute("SELECT evidence FROM images ORDER BY random() LIMIT ?", (cands,))]
            con.close()
            t = time.perf_counter()
            for b in blobs:
                evidence_from_bytes(b)
            decode_ms = 1e3 * (time.perf_counter() - t)
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(
                f"size {n}: gen {gen_s:.0f} s, refresh {refresh_s:.2f} s, cold rebuild {cold_s:.2f} s, "
                f"disk {db_bytes / n / 1024:.1f} KB/img (descriptor+compact {(dv + dc) / 1024:.2f} KB, "
                f"evidence {(de or 0) / 1024:.2f} KB, decoding {cands} of them {decode_ms:.0f} ms), "
                f"index {index.memory_bytes / n:.0f} B/img, max RSS {rss:.0f} MB",
                flush=True,
            )
            sizes_row = (db_bytes / n / 1024, (dv + dc) / 1024, (de or 0) / 1024, index.memory_bytes / n, rss)
            for mode, _ in modes:
                lat, stage, full, agree, recall, own = per_mode[mode]
                st = "/".join(f"{pct(stage[k], 50):.0f}" for k in ("search", "load", "rank"))
                rows.append(
                    (n, mode, pct(lat, 50), pct(lat, 95), st, pct(full, 50), pct(full, 95), own, agree, recall)
                    + sizes_row
                    + (gen_s, cold_s)
                )
                print(
                    f"size {n} {mode}: two-stage p50 {pct(lat, 50):.0f} ms p95 {pct(lat, 95):.0f} ms "
                    f"(search/load/rank p50 {st}), with fit p50 {pct(full, 50):.0f} ms p95 {pct(full, 95):.0f} ms, "
                    f"own top-1 {own:.3f}, agree {agree}, recall {recall}",
                    flush=True,
                )
    finally:
        services.close()
        if not args.keep:
            shutil.rmtree(args.work, ignore_errors=True)
    print(f"\nprobe evidence ms (median over {len(bases)} base probes, not in search+load+rank): {probe_ev_ms:.0f}")
    print(
        "\n| enrolled | re-rank | search+load+rank p50 / p95 ms | search / load / rank p50 ms "
        "| with probe fit p50 / p95 ms | own top-1 | top-1 = exhaustive NMD top-1 | recall@candidates "
        "| disk KB/img (DB file) | descriptor+compact KB/img | evidence KB/img | index B/img | max RSS MB "
        "| generate s | cold index build s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ag = "-" if r[8] is None else f"{r[8]:.3f}"
        rc = "-" if r[9] is None else f"{r[9]:.3f}"
        print(
            f"| {r[0]:,} | {r[1]} | {r[2]:.0f} / {r[3]:.0f} | {r[4]} | {r[5]:.0f} / {r[6]:.0f} | {r[7]:.3f} | {ag} "
            f"| {rc} | {r[10]:.1f} | {r[11]:.2f} | {r[12]:.2f} | {r[13]:.0f} | {r[14]:.0f} "
            f"| {r[15]:.0f} | {r[16]:.2f} |"
        )
    print(f"(cpu count {os.cpu_count()})")


if __name__ == "__main__":
    run(main)
