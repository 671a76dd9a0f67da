"""Recognition at scale: two-stage (FAISS descriptor search -> NMD re-rank) at 1k/100k/1M.

    VMATCH_SHARED_DATA=../shared/data .venv/bin/python -m bench.bench_retrieval \\
        [--sizes 1000,100000,1000000] [--work /tmp/vmatch-scale] [--agreement-at 100000]

The gallery (bench/gallery_scale.py) grows in the service's own SQLite database through the
sizes: real fits of the Cycles and Apollo development images (known poses) under per-vehicle
colour and pattern changes, four views per vehicle, written in bulk. At each size, side by
side in one run:

  * ``search+load+rank ms``: ``app.services.matching.two_stage_rank`` for perturbed probes
    (a held-out real view of an enrolled vehicle under that vehicle's change): the index
    refreshed from the database, searched for ``VMATCH_RETRIEVAL_CANDIDATES`` (300), the
    candidates' compact fits read joined with their image and gallery, NMD re-rank. p50/p95.
  * ``with probe fit ms``: ``recognize_upload`` on the real held-out PNGs (pose search
    included, previews of the top 3). p50/p95.
  * ``agree``: share of probes whose two-stage top-1 image is the exhaustive NMD top-1 over
    every enrolled compact fit (``engine.retrieval.rerank.score_stack``), up to
    ``--agreement-at`` images; ``recall``: the exhaustive top-1 is among the candidates.
  * disk: the database file per image, and the descriptor + compact fit bytes per image;
    memory: the index's bytes per image and the process's resident set.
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
    try:
        for n in sizes:
            t = time.perf_counter()
            gal.grow(n)
            gen_s = time.perf_counter() - t
            t = time.perf_counter()
            retrieval_for(services).refresh("visible")
            refresh_s = time.perf_counter() - t
            rng = np.random.default_rng(n)
            lat = []
            for _ in range(args.latency_probes):
                probe, _ = gal.probe(rng)
                t = time.perf_counter()
                two_stage_rank(services, probe)
                lat.append(1e3 * (time.perf_counter() - t))
            full = []
            for b in bases[: args.fit_probes]:
                up = check_upload(b.probe_file.read_bytes(), b.probe_file.name, settings.max_pixels)
                t = time.perf_counter()
                recognize_upload(services, up, FitOptions("visible", None, b.probe_intrinsics), 3)
                full.append(1e3 * (time.perf_counter() - t))
            agree = recall = None
            if n <= args.agreement_at:
                stacks = gal.stacks()
                ok = hit = 0
                for _ in range(args.probes):
                    probe, _ = gal.probe(rng)
                    seq, d = exhaustive_top1(probe, stacks)
                    ranked, _, _ = two_stage_rank(services, probe)
                    found, _ = retrieval_for(services).candidates(
                        "visible", query_vector(probe), settings.retrieval_candidates
                    )
                    hit += seq in {c.seq for c in found}
                    ok += seq_of(services, ranked[0]["image_id"]) == seq or abs(ranked[0]["nmd"] - d) < 1e-9
                agree, recall = ok / args.probes, hit / args.probes
            cold = Retrieval(services.sessions)
            t = time.perf_counter()
            cold.refresh("visible")
            cold_s = time.perf_counter() - t
            index = retrieval_for(services).refresh("visible")
            db_bytes = sum(p.stat().st_size for p in args.work.glob("vmatch.db*"))
            import sqlite3

            con = sqlite3.connect(args.work / "vmatch.db")
            dv, dc = con.execute("SELECT avg(length(vector)), avg(length(compact)) FROM fit_descriptors").fetchone()
            con.close()
            rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            rows.append(
                (
                    n,
                    gen_s,
                    refresh_s,
                    cold_s,
                    pct(lat, 50),
                    pct(lat, 95),
                    pct(full, 50),
                    pct(full, 95),
                    agree,
                    recall,
                    db_bytes / n / 1024,
                    (dv + dc) / 1024,
                    index.memory_bytes / n,
                    rss,
                )
            )
            print(
                f"size {n}: gen {gen_s:.0f} s, refresh {refresh_s:.2f} s, cold rebuild {cold_s:.2f} s, "
                f"two-stage p50 {pct(lat, 50):.0f} ms p95 {pct(lat, 95):.0f} ms, with fit p50 {pct(full, 50):.0f} "
                f"ms p95 {pct(full, 95):.0f} ms, agree {agree}, recall {recall}, "
                f"disk {db_bytes / n / 1024:.1f} KB/img (descriptor+compact {(dv + dc) / 1024:.2f} KB), "
                f"index {index.memory_bytes / n:.0f} B/img, max RSS {rss:.0f} MB",
                flush=True,
            )
    finally:
        services.close()
        if not args.keep:
            shutil.rmtree(args.work, ignore_errors=True)
    print(
        "\n| enrolled | two-stage p50 / p95 ms (probe fit excluded) | with probe fit p50 / p95 ms "
        "| top-1 agreement | recall@candidates | disk KB/img (DB file) | descriptor+compact KB/img "
        "| index B/img | max RSS MB | generate s | cold index build s |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ag = "-" if r[8] is None else f"{r[8]:.3f}"
        rc = "-" if r[9] is None else f"{r[9]:.3f}"
        print(
            f"| {r[0]:,} | {r[4]:.0f} / {r[5]:.0f} | {r[6]:.0f} / {r[7]:.0f} | {ag} | {rc} | {r[10]:.1f} "
            f"| {r[11]:.2f} | {r[12]:.0f} | {r[13]:.0f} | {r[1]:.0f} | {r[3]:.2f} |"
        )
    print(f"(cpu count {os.cpu_count()})")


if __name__ == "__main__":
    run(main)
