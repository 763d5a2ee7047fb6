"""The package's import graph, read with ``ast``, and the rules it must keep (docs/ARCHITECTURE.md#floors).

``import_graph`` finds every import of a package's own modules, at the top of
a file or inside a function, relative or absolute. ``cycles`` lists the
strongly connected groups of modules; ``upward_imports`` lists the imports
that run from a lower floor to a higher one. Nothing here imports the package.
"""

from __future__ import annotations

import ast
from pathlib import Path

EXTERNAL_FORBIDDEN = ("bpy", "mathutils", "bmesh", "gpu", "gpu_extras")
"""Modules ``core``, ``io`` and ``reader`` may never import."""

PACKAGE_FLOORS = (
    ("kinect_retarget.errors",),
    ("kinect_retarget.core",),
    ("kinect_retarget.io",),
    ("kinect_retarget.reader",),
    ("kinect_retarget.coach_report", "kinect_retarget.batch", "kinect_retarget.evaluation",
     "kinect_retarget.models"),
    ("kinect_retarget.blender",),
    ("kinect_retarget.cli",),
    ("kinect_retarget.__main__", "kinect_retarget"),
)
"""Floors of the package, bottom first: a module imports only from its own floor or the ones below."""

BLENDER_FLOORS = (
    ("kinect_retarget.blender.config", "kinect_retarget.blender.rig"),
    ("kinect_retarget.blender.actions",),
    ("kinect_retarget.blender.takes",),
    ("kinect_retarget.blender.coach",),
    ("kinect_retarget.blender.capture",),
    ("kinect_retarget.blender.ui",),
    ("kinect_retarget.blender.registration", "kinect_retarget.blender"),
)
"""Floors inside ``blender``: config/rig → actions → takes → coach → capture → ui → registration."""


def module_files(root: Path) -> dict[str, Path]:
    """``{dotted module name: file}`` for every ``.py`` under the package folder ``root``."""
    out = {}
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _targets(module: str, is_package: bool, node: ast.AST, known: set[str]) -> list[str]:
    """The dotted names one import statement brings in (``from p import m`` counts module ``p.m`` when it is one)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    base = module.split(".") if is_package else module.split(".")[:-1]
    if node.level:
        base = base[: len(base) - (node.level - 1)]
        prefix = ".".join(base + ([node.module] if node.module else []))
    else:
        prefix = node.module or ""
    out = []
    for alias in node.names:
        full = f"{prefix}.{alias.name}"
        out.append(full if full in known else prefix)
    return out


def import_graph(root: Path) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """``(internal, external)``: per module, the package modules it imports and the top-level outside names."""
    files = module_files(root)
    known = set(files)
    internal: dict[str, set[str]] = {m: set() for m in files}
    external: dict[str, set[str]] = {m: set() for m in files}
    for module, path in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom)):
                continue
            for target in _targets(module, path.name == "__init__.py", node, known):
                name = target
                while name and name not in known and "." in name:
                    name = name.rsplit(".", 1)[0]
                if name in known:
                    if name != module:
                        internal[module].add(name)
                else:
                    external[module].add(target.split(".")[0])
    return internal, external


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Every group of two or more modules that import each other round in a circle (Tarjan's SCCs)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                found.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def floor_of(module: str, floors) -> int | None:
    """The floor whose longest matching prefix names ``module``; None when no floor does."""
    best, best_len = None, -1
    for level, names in enumerate(floors):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > best_len:
                best, best_len = level, len(name)
    return best


def upward_imports(graph: dict[str, set[str]], floors) -> list[tuple[str, str]]:
    """``(importer, imported)`` pairs where a module imports one on a higher floor (both on some floor)."""
    out = []
    for module, targets in sorted(graph.items()):
        here = floor_of(module, floors)
        if here is None:
            continue
        for target in sorted(targets):
            there = floor_of(target, floors)
            if there is not None and there > here:
                out.append((module, target))
    return out


def forbidden_imports(external: dict[str, set[str]], packages, names=EXTERNAL_FORBIDDEN) -> list[tuple[str, str]]:
    """``(module, name)`` where a module of ``packages`` imports one of ``names``."""
    return [(m, n) for m, used in sorted(external.items())
            if any(m == p or m.startswith(p + ".") for p in packages) for n in sorted(used) if n in names]


__all__ = ["PACKAGE_FLOORS", "BLENDER_FLOORS", "EXTERNAL_FORBIDDEN", "module_files", "import_graph", "cycles",
           "floor_of", "upward_imports", "forbidden_imports"]
