"""User templates: OBJ / GLB / glTF / PLY meshes described by a small JSON file each.

``$VMATCH_TEMPLATES_DIR`` holds one ``<name>.json`` per model, for example::

    {
      "category": "sedan",              # required: compact, sedan, pickup, suv or truck
      "file": "sedan.obj",              # mesh path, absolute or relative to the JSON's folder;
                                        #   default: <name>.obj/.glb/.gltf/.ply beside the JSON
      "id": "kenney-sedan",             # default: <name>
      "up_axis": "+y",                  # the file's up and forward axes (default +z and +x) ...
      "forward_axis": "+z",
      "matrix": [[0,0,1],[1,0,0],[0,1,0]],  # ... or a 3x3 file -> vehicle matrix instead
      "length_m": 4.7,                  # rescale to this length (or "scale": factor)
      "parts": {"wheel": ["wheel*"], "window": ["glass*"], "light": ["*lamp*"]},
      "search_triangles": 1500          # size of the pose-search mesh (at most 2000)
    }

``parts`` maps part names to glob patterns (case-insensitive) over the file's geometry
names (OBJ groups, glTF nodes and meshes) and material names; what matches none is body.
The loader rotates the mesh into the contract's vehicle frame (+x forward, +y left =
up x forward, +z up), scales it, recentres it (centred in x and y, lowest point on z = 0)
and builds the search mesh by quadric decimation of each part (``fast_simplification``),
falling back to vertex clustering. Worked number: the Kenney sedan (Y-up, 2.55 units along
+z) with ``length_m`` 4.7 comes out 4.70 x 2.76 x 2.40 m (toy proportions).
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import math
import os
from pathlib import Path

import numpy as np
import trimesh

from engine.core.errors import InputError
from engine.core.mesh import PART_BODY, PART_LIGHT, PART_NAMES, PART_WHEEL, PART_WINDOW, LabeledMesh, Template

from .builtin_shapes import CATEGORIES

MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply")
MAX_SEARCH_TRIANGLES = 2000
SMALL_PIECE = 64  # pieces of at most this many triangles are not decimated
_AXES = {"+x": (1, 0, 0), "-x": (-1, 0, 0), "+y": (0, 1, 0), "-y": (0, -1, 0), "+z": (0, 0, 1), "-z": (0, 0, -1)}
_PART_IDS = {"body": PART_BODY, "window": PART_WINDOW, "wheel": PART_WHEEL, "light": PART_LIGHT}
_KNOWN_KEYS = {
    "category",
    "file",
    "id",
    "up_axis",
    "forward_axis",
    "matrix",
    "length_m",
    "scale",
    "parts",
    "search_triangles",
    "description",
}


def folder_signature(folder: str) -> str:
    """A short hash of the folder's JSON files (names, sizes, times): the cache key."""
    p = Path(folder)
    if not p.is_dir():
        return "missing"
    h = hashlib.sha1()
    for f in sorted(p.glob("*.json")):
        st = f.stat()
        h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:16]


def load_folder(folder: str, reserved_ids: set[str] = frozenset()) -> list[Template]:
    """Every template described in ``folder`` (sorted by id); InputError names the bad file."""
    p = Path(folder)
    if not p.is_dir():
        raise InputError(f"VMATCH_TEMPLATES_DIR {folder!r} is not a folder")
    out: dict[str, Template] = {}
    for jf in sorted(p.glob("*.json")):
        t = load_template(jf)
        if t.id in reserved_ids:
            raise InputError(f"user template {jf.name}: id {t.id!r} is taken by a built-in template; set another 'id'")
        if t.id in out:
            raise InputError(f"user template {jf.name}: id {t.id!r} is used twice in {folder}")
        out[t.id] = t
    return [out[k] for k in sorted(out)]


def load_template(json_path: str | os.PathLike) -> Template:
    """One user template from its JSON description (see the module docstring)."""
    jp = Path(json_path)
    where = f"user template {jp.name}"
    try:
        spec = json.loads(jp.read_text())
    except FileNotFoundError:
        raise InputError(f"{where}: file not found") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{where}: not valid JSON ({exc})") from None
    if not isinstance(spec, dict):
        raise InputError(f"{where}: must hold a JSON object")
    unknown = sorted(set(spec) - _KNOWN_KEYS)
    if unknown:
        raise InputError(f"{where}: unknown field(s) {', '.join(unknown)}")
    category = spec.get("category")
    if category not in CATEGORIES:
        raise InputError(f"{where}: 'category' must be one of {', '.join(CATEGORIES)}, got {category!r}")
    tid = spec.get("id", jp.stem)
    if not isinstance(tid, str) or not tid.strip() or any(c.isspace() for c in tid):
        raise InputError(f"{where}: 'id' must be a non-empty string without spaces")
    mesh_path = _mesh_path(jp, spec, where)
    M = _rotation(spec, where)
    patterns = _part_patterns(spec, where)
    target = spec.get("search_triangles", 1500)
    if not isinstance(target, int) or isinstance(target, bool) or not 100 <= target <= MAX_SEARCH_TRIANGLES:
        raise InputError(f"{where}: 'search_triangles' must be an integer from 100 to {MAX_SEARCH_TRIANGLES}")

    V, F, parts, pieces = _read_labelled(mesh_path, patterns, where)
    V = V @ M.T
    if np.linalg.det(M) < 0:  # a mirroring matrix turns the winding inside out
        F = F[:, ::-1]
    lo, hi = V.min(0), V.max(0)
    scale = _scale(spec, hi[0] - lo[0], where)
    V = (V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])) * scale

    st = mesh_path.stat()
    key = f"user:{mesh_path.resolve()}:{st.st_mtime_ns}:{hashlib.sha1(jp.read_bytes()).hexdigest()[:10]}"
    render = LabeledMesh(f"{key}:render", V, F, parts)
    sV, sF, sP = simplify_labelled(V, F, parts, target, groups=pieces)
    search = LabeledMesh(f"{key}:search", sV, sF, sP)
    meta = {
        "file": str(mesh_path),
        "json": str(jp),
        "parts": {PART_NAMES[i]: int((parts == i).sum()) for i in range(4)},
    }
    return Template(tid, category, render, search, source=f"user:{jp}", meta=meta)


# ---- pieces -------------------------------------------------------------------------------


def _mesh_path(jp: Path, spec: dict, where: str) -> Path:
    if "file" in spec:
        if not isinstance(spec["file"], str):
            raise InputError(f"{where}: 'file' must be a path string")
        p = Path(spec["file"])
        p = p if p.is_absolute() else jp.parent / p
        if not p.is_file():
            raise InputError(f"{where}: mesh file {str(p)!r} not found")
    else:
        cands = [jp.with_suffix(s) for s in MESH_SUFFIXES if jp.with_suffix(s).is_file()]
        if not cands:
            beside = ", ".join(jp.stem + s for s in MESH_SUFFIXES)
            raise InputError(f"{where}: no mesh beside it ({beside}) and no 'file'")
        p = cands[0]
    if p.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"{where}: mesh file must be one of {', '.join(MESH_SUFFIXES)}")
    return p


def _rotation(spec: dict, where: str) -> np.ndarray:
    """File -> vehicle-frame matrix (rows: the vehicle's x, y, z axes in file coordinates)."""
    if "matrix" in spec:
        if "up_axis" in spec or "forward_axis" in spec:
            raise InputError(f"{where}: give either 'matrix' or 'up_axis'/'forward_axis', not both")
        try:
            M = np.asarray(spec["matrix"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{where}: 'matrix' must be a 3x3 list of numbers") from None
        if M.shape != (3, 3) or not np.isfinite(M).all() or abs(np.linalg.det(M)) < 1e-9:
            raise InputError(f"{where}: 'matrix' must be an invertible 3x3 list of numbers")
        return M
    up, fwd = spec.get("up_axis", "+z"), spec.get("forward_axis", "+x")
    for name, ax in (("up_axis", up), ("forward_axis", fwd)):
        if ax not in _AXES:
            raise InputError(f"{where}: '{name}' must be one of {', '.join(_AXES)}, got {ax!r}")
    u, f = np.array(_AXES[up], float), np.array(_AXES[fwd], float)
    if abs(u @ f) > 0.5:
        raise InputError(f"{where}: 'up_axis' and 'forward_axis' must be perpendicular")
    return np.stack([f, np.cross(u, f), u])


def _scale(spec: dict, length: float, where: str) -> float:
    if "length_m" in spec and "scale" in spec:
        raise InputError(f"{where}: give either 'length_m' or 'scale', not both")
    if "length_m" in spec:
        v = spec["length_m"]
        if not _positive(v):
            raise InputError(f"{where}: 'length_m' must be a positive number of metres")
        if length <= 0:
            raise InputError(f"{where}: the mesh has no extent along its forward axis")
        return float(v) / float(length)
    v = spec.get("scale", 1.0)
    if not _positive(v):
        raise InputError(f"{where}: 'scale' must be a positive number")
    return float(v)


def _positive(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _part_patterns(spec: dict, where: str) -> list[tuple[int, list[str]]]:
    parts = spec.get("parts", {})
    if not isinstance(parts, dict):
        raise InputError(f"{where}: 'parts' must map part names to lists of patterns")
    out = []
    for name, pats in parts.items():
        if name not in _PART_IDS:
            raise InputError(f"{where}: unknown part {name!r} (use {', '.join(_PART_IDS)})")
        if isinstance(pats, str):
            pats = [pats]
        if not isinstance(pats, list) or not all(isinstance(x, str) for x in pats):
            raise InputError(f"{where}: part {name!r} must list glob patterns as strings")
        out.append((_PART_IDS[name], [x.lower() for x in pats]))
    return out


def _read_labelled(path: Path, patterns, where: str):
    """All triangles of the file in its own frame, with a part id and a piece (geometry)
    index per face."""
    kw = {"split_groups": True, "group_material": False} if path.suffix.lower() == ".obj" else {}
    try:
        scene = trimesh.load(str(path), force="scene", **kw)
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise InputError(f"{where}: cannot read {path.name} ({type(exc).__name__}: {exc})") from None
    Vs, Fs, Ps, Gs, off = [], [], [], [], 0
    for node in scene.graph.nodes_geometry:
        T, gname = scene.graph[node]
        g = scene.geometry[gname]
        if not isinstance(g, trimesh.Trimesh) or len(g.faces) == 0:
            continue
        mat = getattr(getattr(g.visual, "material", None), "name", None) or ""
        names = [n.lower() for n in (node, gname, mat) if n]
        pid = PART_BODY
        for part_id, pats in patterns:
            if any(fnmatch.fnmatchcase(n, p) for n in names for p in pats):
                pid = part_id
                break
        V = trimesh.transform_points(np.asarray(g.vertices, float), T)
        F = np.asarray(g.faces, np.int64)
        if np.linalg.det(T[:3, :3]) < 0:
            F = F[:, ::-1]
        Vs.append(V)
        Fs.append(F + off)
        Ps.append(np.full(len(F), pid, np.int8))
        Gs.append(np.full(len(F), len(Gs), np.int32))
        off += len(V)
    if not Vs:
        raise InputError(f"{where}: {path.name} holds no triangles")
    V, F = merge_positions(np.vstack(Vs), np.vstack(Fs))
    return V, F, np.concatenate(Ps), np.concatenate(Gs)


def merge_positions(V: np.ndarray, F: np.ndarray, tol: float = 1e-6):
    """Weld vertices that share a position (files split them at UV and normal seams):
    decimation needs a connected surface, and smooth shading needs shared corners."""
    scale = max(float(np.ptp(V, axis=0).max()), 1e-9)
    key = np.round(V / (scale * tol)).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return V[first], inv.reshape(-1)[F]


def simplify_labelled(V: np.ndarray, F: np.ndarray, parts: np.ndarray, target: int, groups: np.ndarray | None = None):
    """A mesh of at most ``target`` triangles with the same parts.

    Each group (default: each part; the loader passes the file's geometries, so a thin door
    panel is not swallowed by the body) is decimated on its own, so labels survive; its share
    of the budget is proportional to its size.
    """
    if len(F) <= target:
        return V, F, parts
    groups = parts if groups is None else groups
    keys = np.unique(groups)
    sizes = {g: int((groups == g).sum()) for g in keys}
    # Small pieces (a door panel, a lamp) stay whole: decimating them tears holes.
    whole = {g for g in keys if sizes[g] <= SMALL_PIECE}
    if sum(sizes[g] for g in whole) > target // 2:
        whole = set()
    left = target - sum(sizes[g] for g in whole)
    rest = sum(sizes[g] for g in keys if g not in whole)
    budget = {g: sizes[g] if g in whole else max(8, int(left * sizes[g] / rest)) for g in keys}
    while sum(budget.values()) > target:  # the minimum of 8 may overshoot on tiny pieces
        big = max(budget, key=budget.get)
        budget[big] -= sum(budget.values()) - target
    Vs, Fs, Ps, off = [], [], [], 0
    for g in keys:
        sel = groups == g
        sub = trimesh.Trimesh(V, F[sel], process=False)
        sub.remove_unreferenced_vertices()
        sv, sf = _decimate(np.asarray(sub.vertices), np.asarray(sub.faces), budget[g])
        Vs.append(sv)
        Fs.append(sf + off)
        # Pieces are single-part; a part-grouping call keeps its label too.
        Ps.append(np.full(len(sf), parts[sel][0], np.int8))
        off += len(sv)
    return np.vstack(Vs), np.vstack(Fs), np.concatenate(Ps)


def _decimate(V: np.ndarray, F: np.ndarray, target: int):
    if len(F) <= target:
        return V, F
    try:
        import fast_simplification
    except ImportError:
        return _cluster(V, F, target)
    sv, sf = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32), target_count=int(target))
    sv, sf = np.asarray(sv, np.float64), np.asarray(sf, np.int64)
    if len(sf) > target:  # the library stops short on some meshes
        return _cluster(sv, sf, target)
    return sv, sf


def _cluster(V: np.ndarray, F: np.ndarray, target: int):
    """Vertex clustering: snap to a grid, merge, drop collapsed faces; the grid coarsens
    until the face count fits."""
    extent = float(np.ptp(V, axis=0).max()) or 1.0
    cell = extent / 64
    while True:
        key = np.floor(V / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        nf = inv[F]
        keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        nf = np.unique(nf[keep], axis=0)
        if len(nf) <= target or cell > extent:
            n = inv.max() + 1
            cnt = np.bincount(inv, minlength=n)[:, None]
            nv = np.zeros((n, 3))
            np.add.at(nv, inv, V)
            return nv / np.maximum(cnt, 1), nf
        cell *= 1.25
