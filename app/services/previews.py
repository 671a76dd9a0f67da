"""Preview PNGs written by fit, match and recognize, served at ``/previews/{name}.png``.

A name is 32 random hex digits, a dash and a kind, e.g. ``3f9c...e1-relit``; anything
else is refused before the file system is touched, so a name can never leave the folder.
Only the newest ``max_previews`` files are kept (previews are throw-away views, not data).
"""

from __future__ import annotations

import os
import re
import threading
import uuid
from pathlib import Path

import numpy as np

from engine.core.errors import NotFoundError
from engine.core.imageio import encode_png

NAME_RE = re.compile(r"^[0-9a-f]{32}-[a-z][a-z_]{0,30}$")


class PreviewStore:
    def __init__(self, folder: Path, max_files: int = 2000, url_prefix: str = "/previews") -> None:
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.max_files = max_files
        self.url_prefix = url_prefix
        self._lock = threading.Lock()
        self._writes = 0

    def save(self, kind: str, image: np.ndarray | bytes) -> str:
        """Write a preview (float image or PNG bytes); returns its URL path."""
        name = f"{uuid.uuid4().hex}-{kind}"
        if not NAME_RE.match(name):
            raise ValueError(f"bad preview kind {kind!r}")
        data = image if isinstance(image, (bytes, bytearray)) else encode_png(image)
        tmp = self.folder / f".{name}.tmp"
        tmp.write_bytes(data)
        os.replace(tmp, self.folder / f"{name}.png")  # readers never see half a file
        with self._lock:
            self._writes += 1
            if self._writes % 50 == 0:
                self.prune()
        return f"{self.url_prefix}/{name}.png"

    def path(self, name: str) -> Path:
        """The file of a preview name (without .png); NotFoundError if bad or gone."""
        if not NAME_RE.match(name):
            raise NotFoundError("no such preview")
        p = self.folder / f"{name}.png"
        if not p.is_file():
            raise NotFoundError("no such preview (previews are kept for a while, then deleted)")
        return p

    def prune(self) -> int:
        """Delete the oldest previews beyond ``max_files``; returns how many went."""
        stamped = []
        for p in self.folder.glob("*.png"):
            try:
                stamped.append((p.stat().st_mtime, p))
            except FileNotFoundError:  # deleted by a concurrent prune
                continue
        files = [p for _, p in sorted(stamped)]
        extra = files[: -self.max_files] if len(files) > self.max_files else []
        for p in extra:
            p.unlink(missing_ok=True)
        return len(extra)
