"""Preview files: random names, strict name check, pruning of the oldest."""

from __future__ import annotations

import os

import numpy as np
import pytest

from app.services.previews import PreviewStore
from engine.core.errors import NotFoundError


def test_save_and_find(tmp_path):
    store = PreviewStore(tmp_path / "p", max_files=10)
    url = store.save("relit", np.full((40, 50, 3), 0.5, np.float32))
    assert url.startswith("/previews/") and url.endswith("-relit.png")
    name = url[len("/previews/") : -len(".png")]
    path = store.path(name)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((tmp_path / "p").glob(".*.tmp"))  # written atomically


@pytest.mark.parametrize(
    "name",
    [
        "../secret",
        "..",
        "a" * 32 + "-relit/../../x",
        "A" * 32 + "-relit",
        "0" * 31 + "-relit",
        "0" * 32,
        "0" * 32 + "-",
        "0" * 32 + "-relit.png",
        "",
    ],
)
def test_names_outside_the_pattern_are_refused(tmp_path, name):
    store = PreviewStore(tmp_path / "p")
    (tmp_path / "secret.png").write_bytes(b"x")
    with pytest.raises(NotFoundError):
        store.path(name)


def test_prune_keeps_the_newest(tmp_path):
    store = PreviewStore(tmp_path / "p", max_files=10)
    urls = [store.save("overlay", b"\x89PNG fake") for _ in range(14)]
    for i, u in enumerate(urls):  # make the order of creation unambiguous
        p = tmp_path / "p" / u.split("/")[-1]
        os.utime(p, (1_000_000 + i, 1_000_000 + i))
    assert store.prune() == 4
    left = sorted(p.name for p in (tmp_path / "p").glob("*.png"))
    assert left == sorted(u.split("/")[-1] for u in urls[4:])
