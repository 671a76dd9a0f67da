"""Fits (and whole NMD matrices) on disk, keyed by image content and engine version, so
reruns of an experiment and extra methods cost little."""

from __future__ import annotations

import functools
import hashlib
import io
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np


def engine_version_tag(templates_dir: str | None = None) -> str:
    """The engine version plus a hash of the engine's source files and of the user template
    folder (``templates_dir``; default the one in force, ``engine.templates.registry.templates_dir``,
    which the pose search also tries): any change to the
    vision code or the templates invalidates cached fits and distances; changes to the
    evaluation code, to engine.decision and engine.evidence (which turn fits and an NMD into an
    answer) and to engine.photometry.paint (the swatch of the fit JSON), none of which changes a
    fit or a distance, do not. The sources are hashed once per process (the code that runs is
    the code imported at start)."""
    import os

    from engine.templates.registry import templates_dir as folder_in_force

    folder = (folder_in_force() if templates_dir is None else templates_dir.strip()) or ""
    sig = ""
    if folder:
        from engine.templates.mesh_files import folder_signature

        sig = f"templates:{os.path.abspath(folder)}|{folder_signature(folder)}"
    return _version_tag(sig)


@functools.lru_cache(maxsize=8)
def _version_tag(templates_signature: str) -> str:
    from engine import __version__

    pkg = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(__version__.encode())
    for p in sorted(pkg.rglob("*.py")):
        rel = p.relative_to(pkg).as_posix()
        # evidence/ and photometry/paint.py read stored fits (cues, the paint swatch of
        # Fit.to_json) and never change a fit or an NMD.
        if rel.startswith(("evaluation/", "decision/", "handover/", "evidence/")) or rel in (
            "retrieval/gallery_sim.py",
            "photometry/paint.py",
        ):
            continue
        h.update(rel.encode())
        h.update(p.read_bytes())
    h.update(templates_signature.encode())
    return f"{__version__}+{h.hexdigest()[:12]}"


class FitCache:
    """Fits on disk keyed by sha256(image bytes, spectrum, engine version tag).

    Layout: ``ROOT/<key[:2]>/<key>.fit`` (``Fit.dumps()``), ``<key>.err`` for an image the
    pipeline could not fit (its message: not retried), ``ROOT/nmd/<key>.npy`` for whole
    distance matrices (keyed by method, version and the ordered fit keys).
    """

    def __init__(self, root: str | Path | None, version: str | None = None) -> None:
        self.root = Path(root) if root is not None else None
        self.version = version or engine_version_tag()

    def key(self, data: bytes, spectrum: str) -> str:
        """The cache key of image bytes ``data`` fitted as ``spectrum`` (with its variant tags)."""
        h = hashlib.sha256(data)
        h.update(b"\0" + spectrum.encode() + b"\0" + self.version.encode())
        return h.hexdigest()

    def _fit_path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.fit"

    def get_fit(self, key: str):
        """The cached Fit of ``key``, None when absent, disabled or unreadable."""
        if self.root is None:
            return None
        p = self._fit_path(key)
        if not p.is_file():
            return None
        from engine.matching.fit import Fit

        try:
            return Fit.loads(p.read_bytes())
        except Exception:  # a truncated or stale entry is recomputed, not fatal
            return None

    def put_fit(self, key: str, fit) -> None:
        """Store ``fit`` under ``key`` (atomic write; nothing when disabled)."""
        if self.root is None:
            return
        blob = fit.dumps()
        _atomic_write(self._fit_path(key), blob.encode() if isinstance(blob, str) else blob)

    def get_error(self, key: str) -> str | None:
        """The message of an image the pipeline could not fit before (same bytes and version)."""
        if self.root is None:
            return None
        p = self._fit_path(key).with_suffix(".err")
        return p.read_text(encoding="utf-8") if p.is_file() else None

    def put_error(self, key: str, message: str) -> None:
        """Remember that ``key``'s image could not be fitted, with the message."""
        if self.root is not None:
            _atomic_write(self._fit_path(key).with_suffix(".err"), message.encode())

    def matrix_key(self, method: str, fit_keys: Sequence[str]) -> str:
        """The key of one method's NMD matrix over the ordered fit keys."""
        h = hashlib.sha256(f"{method}\0{self.version}".encode())
        for k in fit_keys:
            h.update(k.encode())
        return h.hexdigest()

    def get_matrix(self, key: str) -> np.ndarray | None:
        """The cached matrix of ``key``, None when absent or unreadable."""
        if self.root is None:
            return None
        p = self.root / "nmd" / f"{key}.npy"
        try:
            return np.load(p) if p.is_file() else None
        except (OSError, ValueError):
            return None

    def put_matrix(self, key: str, D: np.ndarray) -> None:
        """Store matrix ``D`` under ``key`` (atomic write)."""
        if self.root is None:
            return
        buf = io.BytesIO()
        np.save(buf, D)
        _atomic_write(self.root / "nmd" / f"{key}.npy", buf.getvalue())


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{time.monotonic_ns()}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)
