"""core, io and reader import in a plain interpreter without pulling in bpy or mathutils."""

import subprocess
import sys

from tests.conftest import REPO


def test_core_io_reader_import_without_bpy():
    code = (
        "import sys, importlib, pkgutil\n"
        "import kinect_retarget, kinect_retarget.core, kinect_retarget.io, kinect_retarget.reader\n"
        "for pkg in (kinect_retarget.core, kinect_retarget.io, kinect_retarget.reader):\n"
        "    for m in pkgutil.walk_packages(pkg.__path__, pkg.__name__ + '.'):\n"
        "        if not m.name.endswith('__main__'):\n"
        "            importlib.import_module(m.name)\n"
        "import kinect_retarget.cli\n"
        "bad = [m for m in ('bpy', 'mathutils', 'bmesh') if m in sys.modules]\n"
        "assert not bad, bad\n"
        "print('ok', len(sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("ok")
