"""Recognition at scale: a FAISS index of the enrolled fits' descriptors, kept from the database.

Enrolment writes each image's ``FitDescriptor`` row (descriptor + CompactFit, engine.retrieval)
in the image's own transaction (``descriptor_row``). The in-process index is only a cache of
those rows, so the API stays stateless:

  * refresh: before every search the index reads the rows with ``seq`` above the largest it
    holds less ``REFRESH_LOOKBACK`` (``seq`` only grows; the margin catches a transaction that
    committed after a later one) and adds those it lacks, so an image enrolled by another
    process is searchable at the next request; the first search of a process reads all of them (1,000,000 rows: a few
    seconds) after ``backfill`` has given images enrolled before migration 0005 their row.
  * deletion: the candidates' compact fits are read joined with their image and gallery, so an
    image deleted through any process is never returned; the ids the database no longer has
    leave the index, and the search is repeated if deletions left it short of candidates.

``Retrieval.candidates(spectrum, query, k)`` (the probe's
engine.retrieval.descriptor.query_vector: visibility-weighted inner product search) -> (list of ``Candidate``
nearest first,
``{"search": ms, "load": ms, "indexed": images in the index}``).
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError

from app.db.models import FitDescriptor, Gallery, Image
from engine.evidence.store import attach_evidence
from engine.matching.fit import Fit
from engine.retrieval.compact import CompactFit
from engine.retrieval.descriptor import describe, index_vectors
from engine.retrieval.index import VectorIndex

log = logging.getLogger("vmatch.retrieval")
READ_BATCH = 50_000
# Rows re-read below the largest seq held: on PostgreSQL a transaction can commit after one that
# took a later seq, and its row must not be skipped (SQLite commits one writer at a time).
REFRESH_LOOKBACK = 1000


@dataclass
class Candidate:
    seq: int
    image_id: str
    gallery_id: str
    gallery_name: str
    fit: CompactFit


def descriptor_row(fit: Fit | CompactFit) -> FitDescriptor:
    """The FitDescriptor of a fit (image_id set by the Image relationship)."""
    c = fit if isinstance(fit, CompactFit) else CompactFit.from_fit(fit)
    return FitDescriptor(
        spectrum=c.spectrum, model=c.model, vector=describe(c).astype("<f4").tobytes(), compact=c.dumps()
    )


def backfill(sessions, spectrum: str, batch: int = 200) -> int:
    """Write the missing FitDescriptor rows of ``spectrum`` from the stored full fits; returns
    how many. Another process doing the same at once only costs time (unique image_id)."""
    done = 0
    while True:
        with sessions() as s:
            rows = s.execute(
                select(Image.id, Image.fit_blob)
                .outerjoin(FitDescriptor)
                .where(Image.spectrum == spectrum, FitDescriptor.seq.is_(None), Image.fit_blob != b"")
                .limit(batch)
            ).all()
        if not rows:
            return done
        new = []
        for image_id, blob in rows:
            d = descriptor_row(Fit.loads(blob))
            d.image_id = image_id
            new.append(d)
        try:
            with sessions.begin() as s:
                s.add_all(new)
            done += len(new)
        except IntegrityError:  # another process wrote some of them, or an image went meanwhile
            for d in new:
                try:
                    with sessions.begin() as s:
                        s.add(
                            FitDescriptor(
                                image_id=d.image_id,
                                spectrum=d.spectrum,
                                model=d.model,
                                vector=d.vector,
                                compact=d.compact,
                            )
                        )
                    done += 1
                except IntegrityError:
                    pass
            if len(rows) < batch:
                return done


class Retrieval:
    """One VectorIndex per spectrum, filled and refreshed from ``fit_descriptors``."""

    def __init__(self, sessions) -> None:
        self.sessions = sessions
        self._indexes: dict[str, VectorIndex] = {}
        self._locks: dict[str, threading.Lock] = {}
        self._guard = threading.Lock()
        bind = sessions.kw.get("bind")
        # SQLite commits one writer at a time, in seq order: nothing to look back for there.
        self._lookback = 0 if bind is not None and bind.dialect.name == "sqlite" else REFRESH_LOOKBACK

    def _lock(self, spectrum: str) -> threading.Lock:
        with self._guard:
            return self._locks.setdefault(spectrum, threading.Lock())

    def refresh(self, spectrum: str) -> VectorIndex | None:
        """The spectrum's index with every row written so far (None: nothing enrolled)."""
        with self._lock(spectrum):
            index = self._indexes.get(spectrum)
            if index is None:
                n = backfill(self.sessions, spectrum)
                if n:
                    log.info("wrote the descriptors of %d %s images enrolled before them", n, spectrum)
            after = -1 if index is None else index.max_id - self._lookback
            with self.sessions() as s:
                q = (
                    select(FitDescriptor.seq, FitDescriptor.vector)
                    .where(FitDescriptor.spectrum == spectrum, FitDescriptor.seq > after)
                    .order_by(FitDescriptor.seq)
                    .execution_options(yield_per=READ_BATCH)
                )
                for part in s.execute(q).partitions():
                    seqs = np.fromiter((r[0] for r in part), np.int64, len(part))
                    vecs = np.frombuffer(b"".join(r[1] for r in part), "<f4").reshape(len(part), -1)
                    vecs = index_vectors(vecs)
                    if index is None:
                        index = VectorIndex(vecs.shape[1], metric="ip")
                    new = ~index.contains(seqs)
                    index.add(seqs[new], vecs[new])
            if index is not None:
                self._indexes[spectrum] = index
            return index

    def size(self, spectrum: str) -> int:
        index = self.refresh(spectrum)
        return 0 if index is None else len(index)

    def at_least(self, spectrum: str, n: int) -> bool:
        """Does the spectrum hold ``n`` images or more? It picks the path (two-stage or
        exhaustive, both correct answers): an index already that large is not refreshed for it,
        since ``candidates`` refreshes right before it searches (one refresh a request); a
        smaller one is (galleries grow through other processes)."""
        index = self._indexes.get(spectrum)
        if index is not None and len(index) >= n:
            return True
        return self.size(spectrum) >= n

    def candidates(
        self, spectrum: str, query: np.ndarray, k: int, with_evidence: bool = True
    ) -> tuple[list[Candidate], dict]:
        """The ``k`` enrolled fits best for ``query`` (engine.retrieval.descriptor.query_vector of
        the probe) that still exist (module docstring); ``with_evidence``: each fit's stored
        evidence attached (the fused re-rank's; decoding 300 costs ~0.1 s, so an NMD-only
        re-rank leaves it)."""
        t0 = time.perf_counter()
        index = self.refresh(spectrum)
        if index is None:
            return [], {"search": 1e3 * (time.perf_counter() - t0), "load": 0.0, "indexed": 0}
        search_ms, load_ms = 1e3 * (time.perf_counter() - t0), 0.0  # the refresh counts as search
        for _ in range(4):
            t1 = time.perf_counter()
            ids, _ = index.search(query, k)
            t2 = time.perf_counter()
            found = self._load(ids, with_evidence)
            search_ms += 1e3 * (t2 - t1)
            load_ms += 1e3 * (time.perf_counter() - t2)
            gone = [int(i) for i in ids if int(i) not in found]
            if gone:
                index.remove(gone)
            if not gone or len(found) >= min(k, len(index)):
                break
        info = {"search": search_ms, "load": load_ms, "indexed": len(index)}
        return [found[int(i)] for i in ids if int(i) in found], info

    def _load(self, ids: np.ndarray, with_evidence: bool = True) -> dict[int, Candidate]:
        out: dict[int, Candidate] = {}
        seqs = [int(i) for i in ids]
        with self.sessions() as s:
            for i in range(0, len(seqs), 500):
                q = (
                    select(
                        FitDescriptor.seq,
                        FitDescriptor.image_id,
                        Image.gallery_id,
                        Gallery.name,
                        FitDescriptor.compact,
                        Image.evidence,
                    )
                    .join(Image, Image.id == FitDescriptor.image_id)
                    .join(Gallery, Gallery.id == Image.gallery_id)
                    .where(FitDescriptor.seq.in_(seqs[i : i + 500]))
                )
                for seq, image_id, gallery_id, name, blob, evidence in s.execute(q):
                    fit = CompactFit.loads(blob)
                    if with_evidence:
                        attach_evidence(fit, evidence)  # the re-rank fuses it (app.services.evidence)
                    out[seq] = Candidate(seq, image_id, gallery_id, name, fit)
        return out


def retrieval_for(services) -> Retrieval:
    """The services' Retrieval (made on first use, kept in ``services.extras``)."""
    r = services.extras.get("retrieval")
    if r is None:
        r = services.extras.setdefault("retrieval", Retrieval(services.sessions))
    return r
