"""A FAISS vector index of fit descriptors keyed by 64-bit ids (the database's descriptor seq).

``VectorIndex(dim, metric)``: exact search (``faiss.IndexFlatL2`` or, ``metric="ip"``,
``IndexFlatIP`` - largest inner product first - under ``IndexIDMap2``): at 1,000,000 vectors of
100 float32 (engine.retrieval.descriptor.index_vectors) that is 400 MB and one search is one
pass over them (about 0.1-0.2 s on two cores); exact, so the candidates depend only on the vectors.
``add(ids, vectors)`` (N,) int64 and (N, D) float32, ``remove(ids)``, ``search(q, k)`` ->
(ids (k',), scores (k',)) best first (squared distance up, or inner product down), k' = min(k, size);
``contains(ids)``. ``max_id``
is the largest id ever added: a caller refreshes from a little below it (ids of transactions
that committed late) and adds only what ``contains`` says is new; adding a held id is refused.
"""

from __future__ import annotations

import threading

import faiss
import numpy as np

from engine.core.errors import InputError


class VectorIndex:
    def __init__(self, dim: int, metric: str = "l2") -> None:
        if dim < 1:
            raise InputError(f"a descriptor needs at least one dimension, got {dim}")
        if metric not in ("l2", "ip"):
            raise InputError(f"metric must be l2 or ip, got {metric!r}")
        self.dim = int(dim)
        self.metric = metric
        flat = faiss.IndexFlatL2(self.dim) if metric == "l2" else faiss.IndexFlatIP(self.dim)
        self._index = faiss.IndexIDMap2(flat)
        self._lock = threading.RLock()
        self._ids = np.zeros(0, np.int64)  # sorted: what ``contains`` answers from
        self.max_id = -1

    def __len__(self) -> int:
        return int(self._index.ntotal)

    @property
    def memory_bytes(self) -> int:
        """Vectors plus ids held (the id map's hash table not counted)."""
        return len(self) * (4 * self.dim + 8)

    def add(self, ids, vectors) -> None:
        ids = np.ascontiguousarray(ids, dtype=np.int64).reshape(-1)
        v = np.ascontiguousarray(vectors, dtype=np.float32).reshape(len(ids), -1) if len(ids) else None
        if v is None:
            return
        if v.shape[1] != self.dim:
            raise InputError(f"descriptors have {v.shape[1]} dimensions, the index {self.dim}")
        if not np.isfinite(v).all():
            raise InputError("a descriptor holds NaN or inf")
        with self._lock:
            if np.any(self.contains(ids)) or len(np.unique(ids)) < len(ids):
                raise InputError("an id is already in the index")
            self._index.add_with_ids(v, ids)
            s = np.sort(ids)
            self._ids = np.concatenate([self._ids, s]) if s[0] > self.max_id else np.union1d(self._ids, s)
            self.max_id = max(self.max_id, int(ids.max()))

    def contains(self, ids) -> np.ndarray:
        """(N,) bool: which of ``ids`` the index holds."""
        ids = np.asarray(ids, dtype=np.int64).reshape(-1)
        with self._lock:
            pos = np.minimum(np.searchsorted(self._ids, ids), max(len(self._ids) - 1, 0))
            return (self._ids[pos] == ids) if len(self._ids) else np.zeros(len(ids), bool)

    def remove(self, ids) -> int:
        ids = np.ascontiguousarray(ids, dtype=np.int64).reshape(-1)
        if len(ids) == 0:
            return 0
        with self._lock:
            self._ids = np.setdiff1d(self._ids, ids, assume_unique=False)
            return int(self._index.remove_ids(faiss.IDSelectorBatch(ids)))

    def search(self, query, k: int) -> tuple[np.ndarray, np.ndarray]:
        q = np.ascontiguousarray(query, dtype=np.float32).reshape(1, -1)
        if q.shape[1] != self.dim:
            raise InputError(f"the query has {q.shape[1]} dimensions, the index {self.dim}")
        with self._lock:
            k = min(int(k), len(self))
            if k <= 0:
                return np.zeros(0, np.int64), np.zeros(0, np.float32)
            d, i = self._index.search(q, k)
        keep = i[0] >= 0
        return i[0][keep], d[0][keep]
