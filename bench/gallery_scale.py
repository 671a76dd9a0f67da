"""Bulk writing of large honest galleries into the service's own database (bench helper).

Base fits: every image of the Cycles and Apollo development galleries fitted at its known pose
(``bench.common.fit_cases``, cached). Each vehicle's first ``GALLERY_VIEWS`` views make
the gallery; its last view is held out for probes. Gallery vehicle v copies base vehicle
``v % n_bases`` under its own ``engine.retrieval.gallery_sim.Perturbation`` (colour per part,
pattern), each of its images one real view's compact fit times that change times image noise.
Rows go to ``galleries``, ``images`` and ``fit_descriptors`` (the real descriptor and compact
fit), with ``executemany`` in one transaction per chunk. The image rows hold empty original,
thumbnail and full-fit bytes: the two-stage path reads only ``fit_descriptors`` and
``images.evidence``, and the disk figure is then what ``VMATCH_STORE_FULL_FITS=false`` stores,
uploads left out (the bench says so).

Evidence (``images.evidence``, engine.evidence.store bytes, what enrolment stores): the base
view's own ``fit_evidence`` (pose confidence, shape and detail descriptors: the vehicle's), its
paint read again by ``engine.photometry.paint.paint_estimate`` from the view's per-face image
colours under the vehicle's change: linear colour times ``Perturbation.factors`` of the render
mesh (body, window, wheel and light factors and the pattern) times image noise, clipped at 1
(saturation), so the swatch follows what the change does to the photographed body. E.g. the red
apollo-dev a0_0 (Lab 27.2, 38.9, 23.9) with its body faces times (1.4, 0.9, 1.0) reads (28.6,
45.8, 28.3). The paint's reliability (faces seen, windows, pose) is the base's. Cost: ~2.4 ms
of paint estimate and ~0.6 ms of encoding per image (4.3 KB each on average); with the rest of
the bulk write 5-11 ms per image on the shared 2-core machine (544 s from 1,000 to 100,000). The
probe (``Gallery.probe``) gets its paint the same way from the held-out view, and the base
probe's shape and detail (its ``fit_evidence``, timed once per base: ``Base.probe_evidence_ms``).
"""

from __future__ import annotations

import dataclasses
import json
import sqlite3
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from bench.common import fit_cases, load_cases, shared_data
from engine.evidence.cues import FitEvidence, fit_evidence
from engine.evidence.store import evidence_to_bytes
from engine.matching.fit import Fit
from engine.photometry.paint import paint_estimate, srgb_decode, srgb_encode, srgb_to_lab
from engine.retrieval.compact import CompactFit
from engine.retrieval.descriptor import describe_many
from engine.retrieval.gallery_sim import Perturbation, noisy

GALLERY_VIEWS = 4


@dataclass
class Base:
    vehicle: str
    model: str
    views: list[CompactFit]  # gallery views
    probe: Fit  # the held-out view (full fit)
    probe_file: Path
    probe_intrinsics: str
    evidence: list[FitEvidence]  # the gallery views' own evidence
    raw: list[tuple[np.ndarray, np.ndarray]]  # the gallery views' (raw_texels, raw_count)
    probe_evidence: FitEvidence
    probe_evidence_ms: float  # what fit_evidence cost on the probe's full fit


def changed_faces(raw: np.ndarray, fac: np.ndarray) -> np.ndarray:
    """The faces' sRGB colours ``raw`` (F, C) under linear factors ``fac`` (F, C), clipped at 1."""
    return srgb_encode(np.clip(srgb_decode(raw) * fac, 0.0, 1.0)).astype(np.float32)


def changed_paint(
    ev: FitEvidence, raw: np.ndarray, count: np.ndarray, parts: np.ndarray, fac: np.ndarray
) -> FitEvidence:
    """``ev`` with the paint ``paint_estimate`` reads from the faces' sRGB colours ``raw`` (F, C)
    with linear factors ``fac`` (F, C) applied (module docstring); unchanged when unknown."""
    return paint_of_faces(ev, changed_faces(raw, fac), count, parts)


def paint_of_faces(ev: FitEvidence, seen: np.ndarray, count: np.ndarray, parts: np.ndarray) -> FitEvidence:
    """``ev`` with the paint read from the (changed) faces' sRGB colours ``seen``."""
    if not np.isfinite(ev.lab).all():
        return ev
    rgb = np.asarray(paint_estimate(seen, count, parts, for_comparison=True)[0], np.float64)
    if not np.isfinite(rgb).all():
        return ev
    return dataclasses.replace(ev, lab=srgb_to_lab(rgb))


def load_bases(cache_root: Path, datasets=("cycles-dev", "apollo-dev")) -> list[Base]:
    bases = []
    for ds in datasets:
        cases = load_cases(shared_data() / ds / "galleries")
        fits = fit_cases(cases, cache_root / f"{ds}_fits")
        by: dict[str, list] = {}
        for c, f in zip(cases, fits):
            by.setdefault(c["vehicle"], []).append((c, f))
        for vid, items in by.items():
            c_last, f_last = items[-1]
            K = c_last["K"]
            t0 = time.perf_counter()
            probe_ev = fit_evidence(f_last)
            probe_ms = 1e3 * (time.perf_counter() - t0)
            views = [f for _, f in items[:GALLERY_VIEWS]]
            bases.append(
                Base(
                    vid,
                    items[0][1].model,
                    [CompactFit.from_fit(f) for f in views],
                    f_last,
                    Path(c_last["file"]),
                    f"{K.fx},{K.fy},{K.cx},{K.cy}",
                    [fit_evidence(f) for f in views],
                    [(np.asarray(f.raw_texels, np.float32), np.asarray(f.raw_count)) for f in views],
                    probe_ev,
                    probe_ms,
                )
            )
    return bases


@dataclass
class Gallery:
    """Entries kept in memory for the exhaustive reference (up to ``keep_up_to`` images)."""

    db: Path
    bases: list[Base]
    seed: int = 7
    keep_up_to: int = 0
    vehicles: int = 0
    images: int = 0
    kept: dict = field(default_factory=dict)  # model -> lists of (seqs, texels f16, mean colour)
    # zlib lets go of the GIL: two threads compress while numpy works (the machine has two cores).
    _pool: ThreadPoolExecutor = field(default_factory=lambda: ThreadPoolExecutor(2))

    def perturbation(self, vehicles: np.ndarray) -> Perturbation:
        """Vehicle v's change, the same whenever asked (seeded by v)."""
        ps = [Perturbation.random(np.random.default_rng([self.seed, int(v)]), 1, 3) for v in vehicles]
        return Perturbation(
            np.concatenate([p.colour for p in ps]),
            np.concatenate([p.waves for p in ps]),
            np.concatenate([p.phase for p in ps]),
        )

    def grow(self, n_images: int, chunk_vehicles: int = 2500) -> None:
        """Add vehicles until the gallery holds ``n_images`` images (GALLERY_VIEWS each)."""
        con = sqlite3.connect(self.db)
        con.execute("PRAGMA journal_mode=WAL")
        con.execute("PRAGMA synchronous=NORMAL")
        target = n_images // GALLERY_VIEWS
        while self.vehicles < target:
            vs = np.arange(self.vehicles, min(target, self.vehicles + chunk_vehicles))
            self._write(con, vs)
            self.vehicles = int(vs[-1]) + 1
        con.close()

    def _write(self, con, vs: np.ndarray) -> None:
        now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M:%S.%f")
        gal, img, desc = [], [], []
        nb = len(self.bases)
        rng = np.random.default_rng([self.seed, int(vs[0]), 1])
        gid = {int(v): uuid.uuid4().hex for v in vs}
        for v in vs:
            gal.append((gid[int(v)], f"bench-{int(v)}", "visible", now))
        for b in range(nb):
            mine = vs[vs % nb == b]
            if len(mine) == 0:
                continue
            base = self.bases[b]
            t = base.views[0].template
            p = self.perturbation(mine)
            fac = p.factors(t.search).astype(np.float32)  # (B, S, C)
            mfac = p.mean_colour_factor(t.search)
            rfac = p.factors(t.render).astype(np.float32)  # (B, F render, C): the paint's faces
            parts = t.render.face_parts
            for view, ev, (raw, count) in zip(base.views, base.evidence, base.raw):
                tex = noisy(view.search_albedo.astype(np.float32)[None] * fac, rng).astype(np.float16)
                mean = view.mean_colour[None] * mfac
                vec = describe_many(t, tex, mean)
                seqs = np.arange(len(mine)) + self.images + 1 + len(desc)
                blobs = self._pool.map(
                    lambda k: CompactFit(
                        base.model, "visible", tex[k], view.albedo * mfac[k], mean[k], view.confidence
                    ).dumps(),
                    range(len(mine)),
                )
                seen = noisy(rfac, rng)
                evs = self._pool.map(
                    lambda k: evidence_to_bytes(changed_paint(ev, raw, count, parts, seen[k])), range(len(mine))
                )
                fj = json.dumps({"model": base.model})
                for k, (v, blob, evb) in enumerate(zip(mine, blobs, evs)):
                    iid = uuid.uuid4().hex
                    img.append(
                        (
                            iid,
                            gid[int(v)],
                            "visible",
                            f"v{int(v)}.png",
                            "image/png",
                            "0" * 64,
                            640,
                            480,
                            fj,
                            b"",
                            b"",
                            b"",
                            evb,
                            now,
                        )
                    )
                    desc.append((int(seqs[k]), iid, "visible", base.model, vec[k].astype("<f4").tobytes(), blob))
                if self.images + len(desc) <= self.keep_up_to:
                    self.kept.setdefault(base.model, []).append((seqs, tex, mean))
        with con:
            con.executemany("INSERT INTO galleries (id, name, spectrum, created_at) VALUES (?,?,?,?)", gal)
            con.executemany(
                "INSERT INTO images (id, gallery_id, spectrum, filename, media_type, sha256, width, "
                "height, fit_json, fit_blob, original, thumbnail, evidence, created_at) "
                "VALUES (?,?,?,?,?,?,?,?,?,?,?,?,?,?)",
                img,
            )
            con.executemany(
                "INSERT INTO fit_descriptors (seq, image_id, spectrum, model, vector, compact) VALUES (?,?,?,?,?,?)",
                desc,
            )
        self.images += len(desc)

    def stacks(self) -> dict:
        """model -> (seqs (N,), texels (N, S, C) float16, mean colours (N, C)) of the kept entries."""
        return {
            m: (
                np.concatenate([a for a, _, _ in parts]),
                np.concatenate([b for _, b, _ in parts]),
                np.concatenate([c for _, _, c in parts]),
            )
            for m, parts in self.kept.items()
        }

    def probe(self, rng: np.random.Generator) -> tuple[Fit, int]:
        """A full probe fit of a random enrolled vehicle, seen in its base's held-out view
        (its match albedo, mean colour and per-face image colours under the vehicle's change,
        plus image noise), its evidence attached: the held-out view's shape and detail, the
        paint read from the changed faces (module docstring)."""
        v = int(rng.integers(self.vehicles))
        base = self.bases[v % len(self.bases)]
        f = base.probe
        p = self.perturbation(np.array([v]))
        mesh = f.template.render
        out = Fit(**{k: getattr(f, k) for k in f.__dataclass_fields__ if k != "_cache"})
        out.match_albedo = noisy(f.comparable_albedo() * p.factors(mesh)[0].astype(np.float32), rng)
        out.mean_colour = f.mean_colour * p.mean_colour_factor(mesh)[0]
        out.raw_texels = changed_faces(f.raw_texels, noisy(p.factors(mesh)[0].astype(np.float32), rng))
        out._cache["evidence"] = paint_of_faces(base.probe_evidence, out.raw_texels, f.raw_count, mesh.face_parts)
        return out, v
