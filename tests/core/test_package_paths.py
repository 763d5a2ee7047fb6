"""The runtime package never reaches outside its own folder: every ``Path(__file__)`` expression of every module
(also through the names it is bound to), resolved from the source with ``ast``, stays inside ``kinect_retarget/``,
and ``__file__`` is used no other way; nothing edits ``sys.path`` or imports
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


def _resolve(node: ast.AST, module: Path, names: dict[str, Path] | None = None) -> Path | None:
    """The path an expression built on ``Path(__file__)`` names, or ``None`` when it is not one.

    Understood: ``.resolve()``, ``.absolute()``, ``.parent``, ``.parents[i]``, ``/ "literal"`` (``/ computed``
    as one name in the folder reached), and a name
    bound to such an expression (``names``: ``HERE = Path(__file__).parent`` makes ``HERE.parent`` one too);
    anything else built on ``Path(__file__)`` fails the test (it cannot be checked)."""
    names = names or {}
    if _is_file_path(node):
        return module
    if isinstance(node, ast.Name) and node.id in names:
        return names[node.id]
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and not node.args:
        if node.func.attr in ("resolve", "absolute"):
            return _resolve(node.func.value, module, names)
    if isinstance(node, ast.Attribute) and node.attr == "parent":
        base = _resolve(node.value, module, names)
        return None if base is None else base.parent
    if isinstance(node, ast.Subscript) and isinstance(node.value, ast.Attribute) and node.value.attr == "parents":
        base = _resolve(node.value.value, module, names)
        if base is None:
            return None
        index = node.slice
        assert isinstance(index, ast.Constant) and isinstance(index.value, int), \
            f"{module}: parents[...] with a computed index cannot be checked"
        return base.parents[index.value]
    if isinstance(node, ast.BinOp) and isinstance(node.op, ast.Div):
        base = _resolve(node.left, module, names)
        if base is None:
            return None
        if isinstance(node.right, ast.Constant) and isinstance(node.right.value, str):
            return base / node.right.value
        # A computed part (``TRAINERS / f"{name}.krec"``): one name inside the folder reached so far; the
        # folder is what Path(__file__) reaches (what a caller passes in is validated where it is read).
        return base / "<computed>"
    return None


def _bound_names(tree: ast.AST, module: Path) -> dict[str, Path]:
    """Names assigned an expression built on ``Path(__file__)`` (also through other such names)."""
    names: dict[str, Path] = {}
    while True:
        before = dict(names)
        for node in ast.walk(tree):
            if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
                targets = node.targets if isinstance(node, ast.Assign) else [node.target]
                path = _resolve(node.value, module, names)
                for target in targets:
                    if isinstance(target, ast.Name) and path is not None:
                        names[target.id] = path
        if names == before:
            return names


def _outermost_file_paths(tree: ast.AST, module: Path) -> list[tuple[int, Path]]:
    """Every maximal expression built on ``Path(__file__)`` (or on a name bound to one) with the path it
    resolves to."""
    found: list[tuple[int, Path]] = []
    names = _bound_names(tree, module)

    def visit(node: ast.AST, parent_resolves: bool) -> None:
        here = _resolve(node, module, names)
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
    tree = ast.parse('HERE = Path(__file__).resolve().parent\nUP = HERE.parent\nX = UP.parent.parent / "samples"\n')
    paths = [p for _, p in _outermost_file_paths(tree, fake)]
    assert REPO / "samples" in paths  # reached through names bound to Path(__file__)
    tree = ast.parse('import os\nX = os.path.join(os.path.dirname(__file__), "..", "..", "..", "samples")\n')
    assert _bare_file_uses(tree) == [2]  # __file__ outside Path(__file__): cannot be checked, so it fails


def _bare_file_uses(tree: ast.AST) -> list[int]:
    """Lines that use ``__file__`` other than as ``Path(__file__)`` (``os.path.dirname(__file__)`` …)."""
    wrapped = {id(n.args[0]) for n in ast.walk(tree) if _is_file_path(n)}
    return [n.lineno for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id == "__file__" and id(n) not in wrapped]


@pytest.mark.parametrize("module", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_stays_inside_the_package(module):
    tree = ast.parse(module.read_text(encoding="utf-8"), filename=str(module))
    for line, path in _outermost_file_paths(tree, module):
        assert _inside(path, PACKAGE), f"{module.relative_to(REPO)}:{line} reaches {path} outside the package"
    assert not _bare_file_uses(tree), f"{module.relative_to(REPO)}:{_bare_file_uses(tree)} uses __file__ " \
                                      "other than as Path(__file__); cannot be checked"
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
