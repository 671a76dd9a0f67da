"""In-process cache of deserialised fits, keyed by enrolled image id.

Recognition compares a probe with every enrolled image; ``Fit.loads`` of a thousand blobs
would cost more than the comparison itself, so fits stay in memory once loaded (LRU, bounded
by ``VMATCH_FIT_CACHE_SIZE``). Images are immutable once enrolled, so entries never go stale;
deleting an image or gallery evicts its entries.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable
from typing import Any


class FitCache:
    def __init__(self, max_entries: int = 20000) -> None:
        self.max_entries = max_entries
        self._items: OrderedDict[str, Any] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def __len__(self) -> int:
        return len(self._items)

    def put(self, image_id: str, fit: Any) -> None:
        if self.max_entries <= 0:
            return
        with self._lock:
            self._items[image_id] = fit
            self._items.move_to_end(image_id)
            while len(self._items) > self.max_entries:
                self._items.popitem(last=False)

    def evict(self, image_ids: Iterable[str]) -> None:
        with self._lock:
            for i in image_ids:
                self._items.pop(i, None)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()

    def get_many(self, image_ids: list[str], load: Callable[[list[str]], dict[str, Any]]) -> list[Any]:
        """Fits for ``image_ids`` in order; ``load(missing_ids) -> {id: fit}`` fills the gaps.
        An id the loader does not return (deleted meanwhile) gives None."""
        with self._lock:
            found = {i: self._items[i] for i in image_ids if i in self._items}
            for i in found:
                self._items.move_to_end(i)
        missing = [i for i in image_ids if i not in found]
        self.hits += len(found)
        self.misses += len(missing)
        if missing:
            loaded = load(missing)
            for i, fit in loaded.items():
                self.put(i, fit)
            found.update(loaded)
        return [found.get(i) for i in image_ids]
