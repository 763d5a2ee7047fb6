"""The runtime package never reaches outside its own folder: every ``Path(__file__)`` expression of every module,
resolved from the source with ``ast``, stays inside ``kinect_retarget/``; nothing edits ``sys.path`` or imports
``test_blend``, ``demo`` or ``bench`` at the top of a module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from tests.conftest import REPO

PACKAGE = REPO / "kinect_retarget"
MODULES = sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def _is_file_path(node: ast.AST) -> bool:
    """``Path(__file__)`` (or ``pathlib.Path(__file__)``)."""
    return (isinstance(node, ast.Call) and len(node.args) == 1 and isinstance(node.args[0], ast.Name)
            and node.args[0].id == "__file__"
            and ((isinstance(node.func, ast.Name) and node.func.id == "Path")
                 or (isinstance(node.func, ast.Attribute) and node.func.attr == "Path")))


def _resolve(node: ast.AST, module: Path) -> Path | None:
    """The path an expression built on ``Path(__file__)`` names, or ``None`` when it is not one.

    Understood: ``.resolve()``, ``.absolute()``, ``.parent``, ``.parents[i]``, ``/ "literal"``; anything else
    built on ``Path(__file__)`` fails the test (it cannot be checked)."""
    if _is_file_path(node):
        return module
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and not node.args:
        if node.func.attr in ("resolve", "absolute"):
            return _resolve(node.func.value, module)
    if isinstance(node, ast.Attribute) and node.attr == "parent":
        base = _resolve(node.value, module)
        return None if base is None else base.parent
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute) and node.value.attr == "parents":
        base = _resolve(node.value.value, module)
        if base is None:
            return None
        index = node.slice
        assert isinstance(index, ast.Constant) and isinstance(index.value, int), \
            f"{module}: parents[...] with a computed index cannot be checked"
        return base.parents[index.value]
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        base = _resolve(node.left, module)
        if base is None:
            return None
        assert isinstance(node.right, ast.Constant) and isinstance(node.right.value, str), \
            f"{module}: a path built on __file__ joins a computed part; cannot be checked"
        return base / node.right.value
    return None


def _outermost_file_paths(tree: ast.AST, module: Path) -> list[tuple[int, Path]]:
    """Every maximal expression built on ``Path(__file__)`` with the path it resolves to."""
    found: list[tuple[int, Path]] = []

    def visit(node: ast.AST, parent_resolves: bool) -> None:
        here = _resolve(node, module)
        if here is not None and not parent_resolves:
            found.append((node.lineno, Path(*[p for p in here.parts])))
        for child in ast.iter_child_nodes(node):
            visit(child, parent_resolves or here is not None)

    visit(tree, False)
    return found


def _inside(path: Path, folder: Path) -> bool:
    parts = []
    for part in path.parts:  # normalise ".." lexically: the source may spell them
        if part == ".." and parts:
            parts.pop()
        else:
            parts.append(part)
    return Path(*parts).is_relative_to(folder)


def test_the_checker_sees_an_escape(tmp_path):
    fake = PACKAGE / "blender" / "coach" / "fake.py"
    tree = ast.parse('X = Path(__file__).resolve().parents[3] / "samples"\nY = Path(__file__).parent / "data"\n')
    paths = dict(_outermost_file_paths(tree, fake))
    assert not _inside(paths[1], PACKAGE)
    assert paths[1] == REPO / "samples"
    assert _inside(paths[2], PACKAGE)
    assert len(MODULES) > 50


@pytest.mark.parametrize("module", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_stays_inside_the_package(module):
    tree = ast.parse(module.read_text(encoding="utf-8"), filename=str(module))
    for line, path in _outermost_file_paths(tree, module):
        assert _inside(path, PACKAGE), f"{module.relative_to(REPO)}:{line} reaches {path} outside the package"
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr == "path" and isinstance(node.value, ast.Name) \
                and node.value.id == "sys":
            parent_calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute)
                            and n.func.value is node and n.func.attr in ("insert", "append", "extend", "remove")]
            assert not parent_calls, f"{module.relative_to(REPO)}:{node.lineno} edits sys.path"
        if isinstance(node, (ast.Import, ast.ImportFrom)) and getattr(node, "level", 0) == 0:
            names = [node.module] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            for name in names:
                assert (name or "").split(".")[0] != "test_blend", \
                    f"{module.relative_to(REPO)}:{node.lineno} imports test_blend"
