"""The engine's package layering: one-way imports, no cycles, small modules.

Layers (bottom to top; a package may import only from packages of a lower layer, and
``app`` sits above all of them). A later import "back up" fails here, with the offending
module and line named."""

from __future__ import annotations

import ast
import importlib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
LAYERS = {
    "core": 0,
    "templates": 1,
    "render": 1,
    "handover": 1,
    "pose": 2,
    "photometry": 2,
    "matching": 3,
    "sim": 3,
    "decision": 4,
    "retrieval": 4,
    "evidence": 5,
    "evaluation": 6,
}
APP_LAYER = 7
MAX_LINES = 400


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def imports_of(path: Path) -> list[tuple[str, int]]:
    """Every module ``path`` imports (at any depth, lazy imports included) with its line."""
    me = module_name(path)
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(a.name, node.lineno) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            # ``from engine.pose import library`` depends on the submodule engine.pose.library;
            # ``from engine.pose import recover_pose`` on the package.
            subs = [f"{target}.{a.name}" for a in node.names]
            subs = [s for s in subs if (ROOT / (s.replace(".", "/") + ".py")).exists()]
            out += [(s, node.lineno) for s in subs]
            if len(subs) < len(node.names):
                out.append((target, node.lineno))
    return [(t, n) for t, n in out if t.split(".")[0] in ("engine", "app")]


def layer_of(module: str) -> tuple[str, int] | None:
    parts = module.split(".")
    if parts[0] == "app":
        return "app", APP_LAYER
    if len(parts) < 2 or parts[1] not in LAYERS:
        return None  # engine itself (its __version__)
    return parts[1], LAYERS[parts[1]]


def layering_violations(graph: dict[str, list[tuple[str, int]]]) -> list[str]:
    """``module:line imports target`` for each import that is not one-way downward."""
    bad = []
    for mod, targets in graph.items():
        me = layer_of(mod)
        if me is None:
            continue
        for target, line in targets:
            other = layer_of(target)
            if other is None or other[0] == me[0]:
                continue
            if other[1] >= me[1]:
                bad.append(f"{mod}:{line} imports {target} ({me[0]} may not import {other[0]})")
    return bad


def find_cycle(graph: dict[str, list[tuple[str, int]]]) -> list[str] | None:
    """One import cycle among the graph's modules, as a list of modules, or None."""
    edges = {m: sorted({t for t, _ in ts if t in graph and t != m}) for m, ts in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for t in edges[m]:
            if state.get(t) == 1:
                return stack[stack.index(t) :] + [t]
            if t not in state and (c := visit(t)):
                return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(edges):
        if m not in state and (c := visit(m)):
            return c
    return None


def source_files(top: str) -> list[Path]:
    return sorted(p for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts)


def import_graph() -> dict[str, list[tuple[str, int]]]:
    return {module_name(p): imports_of(p) for p in source_files("engine") + source_files("app")}


# ----------------------------------------------------------------------------- smoke


@pytest.mark.parametrize("path", source_files("engine"), ids=lambda p: module_name(p))
def test_every_engine_module_imports(path):
    importlib.import_module(module_name(path))


# ----------------------------------------------------------------------------- feature


def test_engine_packages_import_only_downward():
    assert layering_violations(import_graph()) == []


def test_no_import_cycles_between_modules():
    assert find_cycle(import_graph()) is None


def test_engine_never_imports_app():
    graph = import_graph()
    back = [
        f"{m}:{line} imports {t}"
        for m, ts in graph.items()
        if m.startswith("engine")
        for t, line in ts
        if t.startswith("app")
    ]
    assert back == []


def test_every_package_is_in_a_layer_and_says_what_it_is_for():
    pkgs = sorted(p.parent.name for p in (ROOT / "engine").glob("*/__init__.py"))
    assert pkgs == sorted(LAYERS)
    for name in pkgs:
        doc = ast.get_docstring(ast.parse((ROOT / "engine" / name / "__init__.py").read_text()))
        assert doc and len(doc.split()) >= 5, f"engine/{name}/__init__.py needs a docstring"
    assert [p.name for p in (ROOT / "engine").glob("*.py")] == ["__init__.py"], "engine/ holds packages only"


def test_modules_stay_small():
    long = {
        str(p.relative_to(ROOT)): n
        for p in source_files("engine") + source_files("app")
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    assert long == {}


# ----------------------------------------------------------------------------- the checks can fail


def test_an_import_back_up_is_reported():
    graph = {"engine.core.camera": [("engine.pose.search", 12)], "engine.pose.search": [("engine.core.camera", 3)]}
    assert layering_violations(graph) == ["engine.core.camera:12 imports engine.pose.search (core may not import pose)"]
    # Same layer, other package: sideways is not allowed either.
    assert layering_violations({"engine.pose.x": [("engine.photometry.y", 1)]}) != []
    assert layering_violations({"engine.pose.x": [("engine.pose.y", 1), ("engine.core.sh", 2)]}) == []


def test_a_cycle_is_found():
    graph = {"engine.a.x": [("engine.a.y", 1)], "engine.a.y": [("engine.a.z", 1)], "engine.a.z": [("engine.a.x", 1)]}
    assert find_cycle(graph) == ["engine.a.x", "engine.a.y", "engine.a.z", "engine.a.x"]
    assert find_cycle({"engine.a.x": [("engine.a.y", 1)], "engine.a.y": []}) is None


def test_relative_imports_resolve():
    assert module_name(ROOT / "engine/pose/search.py") == "engine.pose.search"
    targets = {t for t, _ in imports_of(ROOT / "engine/pose/search.py")}
    assert {"engine.pose.in_box", "engine.pose.no_box", "engine.core.camera"} <= targets
