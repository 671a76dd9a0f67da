"""The FAISS vector index of descriptors (engine.retrieval.index)."""

from __future__ import annotations

import numpy as np
import pytest

from engine.core.errors import InputError
from engine.retrieval.index import VectorIndex

# ----------------------------------------------------------------------------- smoke


def test_search_returns_the_nearest_ids_first():
    rng = np.random.default_rng(0)
    x = rng.random((500, 8)).astype(np.float32)
    ix = VectorIndex(8)
    ix.add(np.arange(100, 600), x)
    ids, d = ix.search(x[42] + 1e-4, 5)
    assert ids[0] == 142 and len(ids) == 5 and np.all(np.diff(d) >= 0)
    exact = np.argsort(((x - x[42]) ** 2).sum(1))[:5] + 100
    assert set(ids) == set(exact)
    assert len(ix) == 500 and ix.max_id == 599 and ix.memory_bytes == 500 * (8 * 4 + 8)


def test_an_empty_index_answers_nothing():
    ids, d = VectorIndex(4).search(np.zeros(4), 10)
    assert len(ids) == 0 and len(d) == 0


# ----------------------------------------------------------------------------- exception


def test_wrong_dimensions_and_nan_are_refused():
    ix = VectorIndex(4)
    with pytest.raises(InputError):
        ix.add([1], np.zeros((1, 5)))
    with pytest.raises(InputError):
        ix.add([1], np.full((1, 4), np.nan))
    with pytest.raises(InputError):
        ix.search(np.zeros(3), 1)
    with pytest.raises(InputError):
        VectorIndex(0)
    with pytest.raises(InputError):
        VectorIndex(4, metric="cosine")


# ----------------------------------------------------------------------------- feature


def test_removed_ids_are_never_returned_and_more_are_asked_than_held():
    x = np.eye(6, dtype=np.float32)
    ix = VectorIndex(6)
    ix.add(np.arange(6), x)
    assert ix.remove([2, 3, 99]) == 2
    ids, _ = ix.search(x[2], 50)
    assert sorted(ids) == [0, 1, 4, 5]


def test_contains_follows_adds_out_of_order_and_removals():
    ix = VectorIndex(2)
    ix.add([5, 9], np.zeros((2, 2)))
    ix.add([7], np.ones((1, 2)))  # committed late
    assert list(ix.contains([5, 6, 7, 9, 10])) == [True, False, True, True, False]
    ix.remove([9])
    assert list(ix.contains([7, 9])) == [True, False] and ix.max_id == 9
    with pytest.raises(InputError):
        ix.add([5], np.zeros((1, 2)))


def test_inner_product_search_puts_the_largest_first():
    ix = VectorIndex(2, metric="ip")
    ix.add([1, 2, 3], np.array([[1, 0], [3, 0], [0, 5]], np.float32))
    ids, s = ix.search(np.array([1.0, 0.0]), 2)
    assert list(ids) == [2, 1] and s[0] > s[1]
