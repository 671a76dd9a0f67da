"""Part-labelled triangle meshes and the Template record shared by templates and renderer.

Part ids (per face): 0 body, 1 window, 2 wheel, 3 light. Only ``body`` takes part in the
uniform-albedo reflectance work (windows, wheels and lights are other materials).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

PART_BODY, PART_WINDOW, PART_WHEEL, PART_LIGHT = 0, 1, 2, 3
PART_NAMES = ("body", "window", "wheel", "light")


@dataclass(eq=False)
class LabeledMesh:
    """A triangle mesh in the vehicle frame (metres) with one part id per face.

    ``key`` must be unique per distinct geometry: the renderer caches GPU buffers by it.
    """

    key: str
    vertices: np.ndarray  # (V, 3) float64 metres, vehicle frame
    faces: np.ndarray  # (F, 3) int
    face_parts: np.ndarray  # (F,) int8 in PART_*
    crease_angle_deg: float = 35.0  # normals are smooth across edges flatter than this

    def __post_init__(self) -> None:
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        self.face_parts = np.ascontiguousarray(self.face_parts, dtype=np.int8)
        if self.faces.ndim != 2 or self.faces.shape[1] != 3:
            raise ValueError("faces must be (F, 3)")
        if self.face_parts.shape != (len(self.faces),):
            raise ValueError("face_parts must hold one id per face")

    @property
    def n_triangles(self) -> int:
        return int(len(self.faces))

    def scaled(self, scale, key: str) -> LabeledMesh:
        """This mesh stretched per axis of the vehicle frame by ``scale`` (sx, sy, sz) about the
        origin, the same faces and parts, under ``key``. Corner normals are turned by S^-T (a
        linear map x -> S x): exact for the area-weighted average within a crease group, and
        fast; the groups stay this mesh's. Worked number: scale (1, 1, 1.2) takes a vertex at
        z = 1.0 m to 1.2 m and a normal (0, 0.6, 0.8) to (0, 0.6, 0.667) / 0.897."""
        s = np.asarray(scale, dtype=np.float64).reshape(3)
        out = LabeledMesh(key, self.vertices * s, self.faces, self.face_parts, self.crease_angle_deg)
        n = self.corner_normals / s
        out.__dict__["corner_normals"] = n / np.linalg.norm(n, axis=-1, keepdims=True)  # skip the slow rebuild
        return out

    @cached_property
    def trimesh(self) -> trimesh.Trimesh:
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @cached_property
    def face_normals(self) -> np.ndarray:
        """Outward unit normals per face (F, 3), from the winding (counter-clockwise outside)."""
        v = self.vertices[self.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)

    @cached_property
    def corner_normals(self) -> np.ndarray:
        """Per-corner shading normals (F, 3, 3): smooth within a part across edges flatter
        than ``crease_angle_deg``, sharp across creases and part boundaries.

        Why: flat per-face normals would make the Lambertian shading of a rounded roof look
        faceted; fully smooth normals would blur the real creases that edge matching uses.
        """
        fn = self.face_normals
        v = self.vertices[self.faces]
        # Face area weights the average so slivers do not tilt a vertex normal.
        area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
        cos_lim = np.cos(np.radians(self.crease_angle_deg))
        out = np.repeat(fn[:, None, :], 3, axis=1).copy()
        # Every pair of corners sharing a vertex (valence k gives k*k pairs, vectorised):
        # corner i takes the area-weighted normals of the pairs whose faces are close
        # enough in normal and of the same part.
        vid = self.faces.reshape(-1)
        order = np.argsort(vid, kind="stable")
        sv = vid[order]
        starts = np.flatnonzero(np.r_[True, sv[1:] != sv[:-1]])
        sizes = np.diff(np.r_[starts, len(sv)])
        k = np.repeat(sizes, sizes)  # group size of each sorted corner
        g0 = np.repeat(starts, sizes)  # group start of each sorted corner
        i = np.repeat(np.arange(len(sv)), k)
        j = np.repeat(g0, k) + (np.arange(len(i)) - np.repeat(np.cumsum(k) - k, k))
        fi, fj = order[i] // 3, order[j] // 3
        same = ((fn[fi] * fn[fj]).sum(1) >= cos_lim) & (self.face_parts[fi] == self.face_parts[fj])
        w = fn[fj[same]] * area[fj[same], None]
        acc = np.zeros((len(sv), 3))
        for c in range(3):
            acc[:, c] = np.bincount(i[same], weights=w[:, c], minlength=len(sv))
        norm = np.linalg.norm(acc, axis=1, keepdims=True)
        flat_out = out.reshape(-1, 3)
        ok = norm[:, 0] > 1e-12  # all-degenerate neighbourhoods keep the face normal
        flat_out[order[ok]] = acc[ok] / norm[ok]
        return out


@dataclass(eq=False)
class Template:
    """One vehicle template: a detailed render mesh and a low-poly search mesh (<= ~2000 tris).

    ``dimensions_m`` is (length, width, height) of the render mesh's bounding box.
    """

    id: str
    category: str
    render: LabeledMesh
    search: LabeledMesh
    source: str = "builtin"
    meta: dict = field(default_factory=dict)

    @property
    def dimensions_m(self) -> tuple[float, float, float]:
        lo, hi = self.render.vertices.min(0), self.render.vertices.max(0)
        d = hi - lo
        return (float(d[0]), float(d[1]), float(d[2]))

    def mesh(self, lod: str) -> LabeledMesh:
        if lod == "render":
            return self.render
        if lod == "search":
            return self.search
        raise ValueError(f"unknown level of detail {lod!r} (use 'render' or 'search')")

    def describe(self) -> dict:
        """The record ``vmatch models`` prints."""
        return {
            "id": self.id,
            "category": self.category,
            "triangles": self.render.n_triangles,
            "search_triangles": self.search.n_triangles,
            "dimensions_m": [round(x, 3) for x in self.dimensions_m],
            "source": self.source,
        }
