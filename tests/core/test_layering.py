"""The package's imports run one way: no cycles, no import up the floors, core/io/reader free of bpy."""

from __future__ import annotations

import textwrap

from tests.conftest import REPO
from tests.core.layering import (BLENDER_FLOORS, PACKAGE_FLOORS, cycles, forbidden_imports, import_graph,
                                 upward_imports)

PACKAGE = REPO / "kinect_retarget"


def test_the_package_has_no_import_cycle():
    graph, _ = import_graph(PACKAGE)
    assert len(graph) > 90  # every module was read
    assert cycles(graph) == []


def test_no_import_runs_up_the_floors():
    graph, _ = import_graph(PACKAGE)
    assert upward_imports(graph, PACKAGE_FLOORS) == []
    assert upward_imports(graph, BLENDER_FLOORS) == []


def test_core_io_reader_never_import_bpy_or_the_blender_layer():
    graph, external = import_graph(PACKAGE)
    bottom = ("kinect_retarget.core", "kinect_retarget.io", "kinect_retarget.reader")
    assert forbidden_imports(external, bottom) == []
    up = [(m, t) for m, ts in graph.items() if m.startswith(bottom) for t in ts
          if t.startswith(("kinect_retarget.blender", "kinect_retarget.cli"))]
    assert up == []


def test_bench_and_demo_are_not_in_the_runtime_package():
    graph, _ = import_graph(PACKAGE)
    moved = [m for m in graph if m.startswith(("kinect_retarget.bench", "kinect_retarget.reader.bench",
                                                "kinect_retarget.blender.demo", "kinect_retarget.blender.live_measure"))]
    assert moved == []
    assert (REPO / "bench" / "runner.py").is_file() and (REPO / "demo" / "run.py").is_file()


def test_the_checker_fails_on_a_cycle_and_on_an_upward_import(tmp_path):
    """A small package written to disk with a cycle hidden in a function and an import up a floor."""
    pkg = tmp_path / "pkg"
    (pkg / "low").mkdir(parents=True)
    (pkg / "high").mkdir()
    files = {
        "__init__.py": "",
        "low/__init__.py": "",
        "low/a.py": "from . import b\n",
        "low/b.py": "def later():\n    from .a import thing  # the cycle hides in a function\n",
        "low/c.py": "import bpy\nfrom ..high.ui import panel\n",
        "high/__init__.py": "",
        "high/ui.py": "from ..low import c\npanel = 1\n",
    }
    for name, text in files.items():
        (pkg / name).write_text(textwrap.dedent(text))
    graph, external = import_graph(pkg)
    assert graph["pkg.low.b"] == {"pkg.low.a"}
    found = cycles(graph)
    assert ["pkg.low.a", "pkg.low.b"] in found
    assert ["pkg.high.ui", "pkg.low.c"] in found
    floors = (("pkg.low",), ("pkg.high",))
    assert upward_imports(graph, floors) == [("pkg.low.c", "pkg.high.ui")]
    assert forbidden_imports(external, ("pkg.low",)) == [("pkg.low.c", "bpy")]


def test_the_checker_reads_a_graph_without_cycles_as_clean():
    graph = {"p.a": {"p.b"}, "p.b": {"p.c"}, "p.c": set()}
    assert cycles(graph) == []
    assert upward_imports(graph, (("p.c",), ("p.b",), ("p.a",))) == []
    assert upward_imports(graph, (("p.a",), ("p.b",), ("p.c",))) == [("p.a", "p.b"), ("p.b", "p.c")]
