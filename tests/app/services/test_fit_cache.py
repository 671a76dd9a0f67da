"""The in-process fit cache (LRU by image id) and its preloading at start."""

from __future__ import annotations

import time

from app.services.fit_cache import FitCache
from tests.app.conftest import known_pose_fields


def test_get_many_loads_only_misses_and_keeps_order():
    cache = FitCache(max_entries=3)
    calls = []

    def load(ids):
        calls.append(list(ids))
        return {i: f"fit-{i}" for i in ids if i != "gone"}

    assert cache.get_many(["a", "b"], load) == ["fit-a", "fit-b"]
    assert cache.get_many(["b", "c", "gone"], load) == ["fit-b", "fit-c", None]
    assert calls == [["a", "b"], ["c", "gone"]]
    assert (cache.hits, cache.misses) == (1, 4)
    cache.put("d", "fit-d")  # over 3 entries: the least recently used ("a") goes
    assert len(cache) == 3
    assert cache.get_many(["a"], load) == ["fit-a"] and calls[-1] == ["a"]
    cache.evict(["a", "nope"])
    assert cache.get_many(["a"], load) == ["fit-a"] and calls[-1] == ["a"]


def test_zero_size_cache_stores_nothing():
    cache = FitCache(max_entries=0)
    cache.put("a", 1)
    assert len(cache) == 0


def test_stored_fits_are_preloaded_at_start(client_factory, shot):
    c = client_factory(preload_fits=False)
    g = c.post("/v1/galleries", json={"name": "pre"}).json()
    image_id = c.post(f"/v1/galleries/{g['id']}/images", files=[shot.part()], data=known_pose_fields(shot)).json()[
        "images"
    ][0]["id"]
    c.__exit__(None, None, None)
    c2 = client_factory(preload_fits=True)
    cache = c2.app.state.services.fit_cache
    t_end = time.monotonic() + 20
    while len(cache) == 0 and time.monotonic() < t_end:
        time.sleep(0.05)
    loaded = cache.get_many([image_id], lambda ids: {})
    assert loaded[0] is not None and loaded[0].model == "sedan"
