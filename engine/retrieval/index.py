"""A FAISS vector index of fit descriptors keyed by 64-bit ids (the database's descriptor seq).

``VectorIndex(dim)``: exact L2 search (``faiss.IndexFlatL2`` under ``IndexIDMap2``): at
1,000,000 descriptors of 44 float32 that is 176 MB and one search is one pass over them (tens
of milliseconds on two cores); exact, so the candidate list depends only on the descriptors.
``add(ids, vectors)`` (N,) int64 and (N, D) float32, ``remove(ids)``, ``search(q, k)`` ->
(ids (k',), squared distances (k',)) nearest first, k' = min(k, size). ``max_id`` is the largest
id ever added: a caller that adds ids in increasing order refreshes from ``max_id`` on.
"""

from __future__ import annotations

import threading

import faiss
import numpy as np

from engine.core.errors import InputError


class VectorIndex:
    def __init__(self, dim: int) -> None:
        if dim < 1:
            raise InputError(f"a descriptor needs at least one dimension, got {dim}")
        self.dim = int(dim)
        self._index = faiss.IndexIDMap2(faiss.IndexFlatL2(self.dim))
        self._lock = threading.RLock()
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
            self._index.add_with_ids(v, ids)
            self.max_id = max(self.max_id, int(ids.max()))

    def remove(self, ids) -> int:
        ids = np.ascontiguousarray(ids, dtype=np.int64).reshape(-1)
        if len(ids) == 0:
            return 0
        with self._lock:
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
