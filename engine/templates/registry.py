"""The vehicle templates: five built-in approximate models plus the user's own.

Built-ins (ids = categories): ``compact`` 4.0 x 1.75 x 1.45 m, ``sedan`` 4.7 x 1.8 x 1.45 m,
``pickup`` 5.3 x 1.9 x 1.8 m with an open cargo bed, ``suv`` 4.7 x 1.9 x 1.75 m and
``truck`` a 7.0 x 2.45 x 3.3 m box truck (lengths include 4 mm light lenses at each end).
Their shapes come from ``engine.templates.builtin_shapes``; each has a render mesh (~20k triangles,
5-10 cm on the body, the per-texel albedo resolution) and a search mesh (<= 2000 triangles,
same silhouette) for pose search. Frame: the contract's vehicle frame (metres, origin on
the ground under the centre, +x forward, +y left, +z up; wheels touch z = 0).

User templates come from the folder given to ``set_templates_dir`` (the app passes its
``VMATCH_TEMPLATES_DIR`` setting: app.core.config.configure_engine; the engine never reads the
environment; see ``engine.templates.mesh_files``). Everything is built once per process and cached.
"""

from __future__ import annotations

import os
import threading

from engine.core.errors import NotFoundError
from engine.core.mesh import LabeledMesh, Template

from . import builtin_shapes as shapes
from .builtin_shapes import CATEGORIES
from .loft import RENDER, SEARCH
from .mesh_files import folder_signature, load_folder

SHAPES_VERSION = 1  # bump when the generators change: renderer caches meshes by key

_lock = threading.Lock()
_builtins: list[Template] | None = None
_user_cache: dict[str, list[Template]] = {}
_templates_dir: str | None = None  # set_templates_dir: the user template folder (None: built-ins only)


def set_templates_dir(folder: str | os.PathLike | None) -> None:
    """Read user templates from ``folder`` from now on (None or blank: built-ins only)."""
    global _templates_dir
    text = "" if folder is None else str(folder).strip()
    _templates_dir = text or None


def templates_dir() -> str | None:
    """The user template folder in force (``set_templates_dir``), None without one."""
    return _templates_dir


def build_builtin(template_id: str) -> Template:
    """Build one built-in template from its generator (uncached)."""
    spec_fn = shapes.BUILDERS[template_id]
    meshes = {}
    for lod, det in (("render", RENDER), ("search", SEARCH)):
        V, F, parts = spec_fn().build(det)
        meshes[lod] = LabeledMesh(f"builtin:{template_id}:{lod}:v{SHAPES_VERSION}", V, F, parts)
    return Template(
        template_id,
        template_id,
        meshes["render"],
        meshes["search"],
        source="builtin",
        meta={"generator": f"engine.templates.builtin_shapes.{spec_fn.__name__}"},
    )


def builtin_templates() -> list[Template]:
    """The five built-ins in CATEGORIES order (built on first call)."""
    global _builtins
    with _lock:
        if _builtins is None:
            _builtins = [build_builtin(c) for c in CATEGORIES]
        return list(_builtins)


def user_templates() -> list[Template]:
    """Templates from the folder of ``set_templates_dir`` (empty without one); cached per folder state."""
    folder = _templates_dir
    if not folder:
        return []
    key = f"{os.path.abspath(folder)}|{folder_signature(folder)}"
    with _lock:
        hit = _user_cache.get(key)
    if hit is None:
        hit = load_folder(folder, reserved_ids=set(CATEGORIES))
        with _lock:
            _user_cache[key] = hit
    return list(hit)


def list_templates() -> list[Template]:
    """Built-ins first, then user templates (sorted by id)."""
    return builtin_templates() + user_templates()


def get_template(template_id: str) -> Template:
    """The template with this id; NotFoundError names the known ids otherwise."""
    all_t = list_templates()
    for t in all_t:
        if t.id == template_id:
            return t
    known = ", ".join(t.id for t in all_t)
    raise NotFoundError(f"unknown model {template_id!r}; known models: {known}")
