"""Compact reference fits: the regularised albedo map on the template's low-poly search mesh.

Ranking needs from a *reference* fit only its template, spectrum, comparable albedo map
(``Fit.match_albedo``, per triangle of ``template.render``), mean body colour (the colour term)
and uniform albedo (engine.matching.match.nmd_against_many). The full ``Fit.dumps()`` also keeps
the match crop, raw texels and counts: about 340 KB for a Cycles development image. A
``CompactFit`` keeps the match albedo averaged onto ``template.search`` (1,384-1,900 triangles
against 17,552-21,664 on the render mesh), float16, byte-shuffled and zlib-compressed: about
9 KB (e.g. sedan: 1,680 x 3 float16 = 10,080 bytes before compression).

Convention: ``render_to_search(template)[f]`` is the search triangle standing for render
triangle ``f``: the nearest search-triangle centroid of the same part (body, window, wheel,
light). A search triangle's value is the area-weighted mean of its render triangles' values
(NaN ones left out; NaN where none is known). Relit in the target's view, a compact
reference draws render triangle ``f`` with ``search_albedo[render_to_search[f]]``
(``comparable_albedo``), so ``nmd_against_many`` takes a CompactFit where it takes a Fit for
the methods ``full``, ``uniform_albedo`` and ``average_texture`` (``no_illumination`` needs the
raw texels, which are not kept: InputError).
"""

from __future__ import annotations

import json
import struct
import threading
import zlib
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from engine.core.errors import InputError
from engine.core.mesh import Template
from engine.matching.fit import Fit, TemplateById, resolve_template

COMPACT_METHODS = ("full", "uniform_albedo", "average_texture")
_MAGIC = b"VMC1"
_maps: dict[tuple[str, str], np.ndarray] = {}
_maps_lock = threading.Lock()


def render_to_search(template: Template) -> np.ndarray:
    """(F_render,) int64: the search triangle of each render triangle (module docstring); cached."""
    key = (template.render.key, template.search.key)
    m = _maps.get(key)
    if m is not None:
        return m
    rc, sc = template.render.trimesh.triangles_center, template.search.trimesh.triangles_center
    rp, sp = template.render.face_parts, template.search.face_parts
    m = np.empty(len(rc), np.int64)
    for part in np.unique(rp):
        mine, theirs = np.flatnonzero(rp == part), np.flatnonzero(sp == part)
        if len(theirs) == 0:  # the coarse mesh dropped this part: nearest of any part
            theirs = np.arange(len(sc))
        _, j = cKDTree(sc[theirs]).query(rc[mine])
        m[mine] = theirs[j]
    m.setflags(write=False)
    with _maps_lock:
        _maps[key] = m
    return m


def to_search_mesh(render_values: np.ndarray, template: Template) -> np.ndarray:
    """Area-weighted mean of per-render-triangle values (..., F_render, C) onto the search mesh
    (..., F_search, C), float32; NaN values are left out, NaN where nothing is known."""
    m = render_to_search(template)
    S = template.search.n_triangles
    v = np.asarray(render_values, np.float64)
    known = np.isfinite(v).all(-1)
    w = template.render.trimesh.area_faces[None, :] * known.reshape(-1, v.shape[-2])
    flat = np.where(known[..., None], v, 0.0).reshape(-1, v.shape[-2], v.shape[-1])
    out = np.empty((flat.shape[0], S, v.shape[-1]))
    for r in range(flat.shape[0]):
        wsum = np.bincount(m, w[r], S)
        for c in range(v.shape[-1]):
            out[r, :, c] = np.bincount(m, w[r] * flat[r, :, c], S)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[r] /= wsum[:, None]
        out[r][wsum <= 0] = np.nan
    return out.reshape(v.shape[:-2] + (S, v.shape[-1])).astype(np.float32)


@dataclass(eq=False)
class CompactFit(TemplateById):
    """A reference fit reduced to what ranking needs (module docstring).

    ``search_albedo`` (F_search, C) float16; ``albedo`` and ``mean_colour`` (C,) the uniform
    body albedo and mean body colour; ``confidence`` the pose confidence of the full fit.
    """

    model: str
    spectrum: str
    search_albedo: np.ndarray
    albedo: np.ndarray
    mean_colour: np.ndarray
    confidence: float | None = None
    _template: Template | None = field(default=None, repr=False)
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_fit(cls, fit: Fit) -> CompactFit:
        """The fit's albedo averaged onto its template's search mesh at the template's own
        height: a compact fit stores no adapted shape (engine.templates.shape; the same
        triangles), so one made here and one loaded back compare alike."""
        t = resolve_template(fit.model)
        sa = to_search_mesh(fit.comparable_albedo(), t).astype(np.float16)
        return cls(
            fit.model,
            fit.spectrum,
            sa,
            np.asarray(fit.albedo, np.float64),
            np.asarray(fit.mean_colour, np.float64),
            fit.confidence,
            _template=t,
        )

    @property
    def channels(self) -> int:
        return int(self.search_albedo.shape[1])

    def comparable_albedo(self) -> np.ndarray:
        """The render-mesh albedo (F_render, C) float32 this reference is relit with."""
        return self.search_albedo[render_to_search(self.template)].astype(np.float32)

    @property
    def raw_texels(self):
        raise InputError(
            "a compact enrolled fit keeps no raw texels: method no_illumination needs the "
            f"full fit (compact fits rank by {', '.join(COMPACT_METHODS)})"
        )

    raw_count = raw_texels

    def dumps(self) -> bytes:
        """``VMC1``, header length (uint32 LE), JSON header, zlib of the byte-shuffled float16 map."""
        S, C = self.search_albedo.shape
        head = json.dumps(
            {
                "model": self.model,
                "spectrum": self.spectrum,
                "shape": [S, C],
                "albedo": [float(a) for a in self.albedo],
                "mean_colour": [float(a) for a in self.mean_colour],
                "confidence": None if self.confidence is None else float(self.confidence),
            },
            separators=(",", ":"),
        ).encode()
        raw = np.ascontiguousarray(self.search_albedo, "<f2").view(np.uint8).reshape(-1, 2).T.tobytes()
        return _MAGIC + struct.pack("<I", len(head)) + head + zlib.compress(raw, 3)

    @classmethod
    def loads(cls, data: bytes, template: Template | None = None) -> CompactFit:
        if not isinstance(data, (bytes, bytearray, memoryview)) or bytes(data[:4]) != _MAGIC:
            raise InputError("stored compact fit is not a vmatch compact fit")
        data = bytes(data)
        (n,) = struct.unpack("<I", data[4:8])
        head = json.loads(data[8 : 8 + n].decode())
        S, C = head["shape"]
        raw = np.frombuffer(zlib.decompress(data[8 + n :]), np.uint8).reshape(2, -1).T
        sa = np.ascontiguousarray(raw).view("<f2").reshape(S, C)
        return cls(
            head["model"],
            head["spectrum"],
            sa,
            np.array(head["albedo"], np.float64),
            np.array(head["mean_colour"], np.float64),
            head["confidence"],
            _template=template,
        )
