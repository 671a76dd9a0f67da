"""A fit's evidence as bytes, so a service computes it once, at enrolment, and stores it.

``engine.evidence.cues.fit_evidence`` reads a fit's paint, shape and detail (a few hundred
milliseconds a fit); ranking 1,000 enrolled images may not pay that per query, nor after a
restart. ``evidence_to_bytes`` writes a ``FitEvidence`` (and the descriptors inside it) as an
``.npz``: its arrays as arrays, everything else in one JSON tree whose dataclasses are tagged by
class name; ``evidence_from_bytes`` reads it back, building only the evidence classes of this
package (no pickle: a database row cannot make the reader run code).

The record carries ``EVIDENCE_VERSION``, a hash of the sources that compute evidence
(engine/evidence/*.py and engine/photometry/paint.py): evidence written by other code reads as
stale (``StaleEvidence``), and the caller recomputes it from the full fit where it has one.

Worked number: a FitEvidence of a visible fit with a shape descriptor and a detail descriptor
of ~300 cells is ~25 KB; one without descriptors is under 1 KB.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np

FORMAT = "vmatch-fit-evidence-1"
# The evidence classes a record may hold: (module, class). Only these are ever built.
_CLASSES = (
    ("engine.evidence.cues", "FitEvidence"),
    ("engine.evidence.shape", "ShapeDescriptor"),
    ("engine.evidence.detail", "DetailDescriptor"),
    ("engine.evidence.detail", "DetailView"),
)


class StaleEvidence(ValueError):
    """The bytes are not evidence this code wrote (another version, another format, damaged)."""


@functools.lru_cache(maxsize=1)
def evidence_version() -> str:
    """Hash of the sources that compute evidence: a change to any of them makes stored evidence stale."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256(FORMAT.encode())
    for p in sorted((root / "evidence").glob("*.py")) + [root / "photometry" / "paint.py"]:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def _classes() -> dict[str, type]:
    out = {}
    for mod, name in _CLASSES:
        try:
            out[name] = getattr(importlib.import_module(mod), name)
        except (ImportError, AttributeError):  # a descriptor this build does not have
            continue
    return out


def _encode(x, arrays: list[np.ndarray]):
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        name = type(x).__name__
        if name not in _classes():
            raise TypeError(f"{name} is not an evidence class")
        return {"__dc__": name, "f": {f.name: _encode(getattr(x, f.name), arrays) for f in dataclasses.fields(x)}}
    if isinstance(x, np.ndarray):
        arrays.append(np.ascontiguousarray(x))
        return {"__nd__": len(arrays) - 1}
    if isinstance(x, dict):
        return {"__map__": [[_encode(k, arrays), _encode(v, arrays)] for k, v in x.items()]}
    if isinstance(x, tuple):
        return {"__tuple__": [_encode(v, arrays) for v in x]}
    if isinstance(x, list):
        return [_encode(v, arrays) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if x is None or isinstance(x, (bool, int, float, str)):
        return x
    raise TypeError(f"cannot store {type(x).__name__} in evidence")


def _decode(x, arrays):
    if isinstance(x, list):
        return [_decode(v, arrays) for v in x]
    if not isinstance(x, dict):
        return x
    if "__nd__" in x:
        return arrays[f"a{int(x['__nd__'])}"]
    if "__tuple__" in x:
        return tuple(_decode(v, arrays) for v in x["__tuple__"])
    if "__map__" in x:
        return {_hashable(_decode(k, arrays)): _decode(v, arrays) for k, v in x["__map__"]}
    if "__dc__" in x:
        cls = _classes().get(x["__dc__"])
        if cls is None:
            raise StaleEvidence(f"unknown evidence class {x['__dc__']!r}")
        names = {f.name for f in dataclasses.fields(cls)}
        kwargs = {k: _decode(v, arrays) for k, v in x["f"].items() if k in names}
        try:
            return cls(**kwargs)
        except TypeError as e:  # a field this build requires is absent
            raise StaleEvidence(str(e)) from None
    raise StaleEvidence("unexpected object in stored evidence")


def _hashable(k):
    return tuple(k) if isinstance(k, list) else k


def evidence_to_bytes(evidence) -> bytes:
    """``FitEvidence`` -> bytes (module docstring)."""
    arrays: list[np.ndarray] = []
    tree = _encode(evidence, arrays)
    meta = json.dumps({"format": FORMAT, "version": evidence_version(), "tree": tree}).encode()
    buf = io.BytesIO()
    np.savez_compressed(buf, meta=np.frombuffer(meta, np.uint8), **{f"a{i}": a for i, a in enumerate(arrays)})
    return buf.getvalue()


def evidence_from_bytes(data: bytes):
    """bytes -> ``FitEvidence``; ``StaleEvidence`` when they are not this version's evidence."""
    if not data:
        raise StaleEvidence("no evidence stored")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("meta").tobytes())
    except (ValueError, OSError, KeyError, EOFError, zipfile.BadZipFile) as e:
        raise StaleEvidence(f"unreadable evidence: {e}") from None
    if meta.get("format") != FORMAT or meta.get("version") != evidence_version():
        raise StaleEvidence("evidence written by another version")
    out = _decode(meta["tree"], arrays)
    if type(out).__name__ != "FitEvidence":
        raise StaleEvidence("stored evidence is not a FitEvidence")
    return out


def attach_evidence(fit, data: bytes | None) -> bool:
    """Put stored evidence into ``fit``'s memo (what ``fit_evidence`` reads first); False when
    ``data`` is absent or stale (the fit then computes its evidence when first asked)."""
    if fit is None or not data:
        return False
    try:
        fit._cache["evidence"] = evidence_from_bytes(data)
    except StaleEvidence:
        return False
    return True
