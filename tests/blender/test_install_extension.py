"""The built linux-x64 extension zip installs into a fresh user folder, enables, registers and unregisters."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from tests.conftest import REPO

BUILD_PY = REPO / ".venv" / "bpy50" / "bin" / "python"  # the bpy 5.0.1 copy of blender_ext.py builds


def _newest_source_mtime() -> float:
    files = [p for p in (REPO / "kinect_retarget").rglob("*.py")]
    files += [REPO / "blender_manifest.toml", *(REPO / "kinect_retarget" / "data").rglob("*.*"),
              *(REPO / "kinect_retarget" / "presets").glob("*.json")]
    return max(p.stat().st_mtime for p in files if p.exists())


@pytest.fixture(scope="session")
def linux_zip() -> Path:
    if not BUILD_PY.exists():
        pytest.skip("the bpy 5.0.1 venv is missing; run make setup")
    dist = REPO / "build" / "test-dist"
    zips = list(dist.glob("*linux_x64.zip"))
    if not zips or zips[0].stat().st_mtime < _newest_source_mtime():
        proc = subprocess.run([str(BUILD_PY), str(REPO / "tools" / "build_extension.py"), "--dist", str(dist),
                               "--quiet"], capture_output=True, text=True, timeout=1800)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        zips = list(dist.glob("*linux_x64.zip"))
    assert len(zips) == 1
    return zips[0]


INSTALL_SCRIPT = textwrap.dedent('''
    import sys, bpy, addon_utils
    zip_path = sys.argv[-1]
    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    name = "bl_ext.user_default.kinect_retarget"
    assert name in {a.module for a in bpy.context.preferences.addons}, "not enabled"
    mod = sys.modules[name]
    assert hasattr(bpy.types, "VIEW3D_PT_kinect_capture"), "sidebar panel not registered"
    # The bundled wheels import inside Blender.
    import scipy, sklearn, usb, pythonosc  # noqa: F401
    for _ in range(2):
        bpy.ops.preferences.addon_disable(module=name)
        assert not hasattr(bpy.types, "VIEW3D_PT_kinect_capture"), "panel left behind after disable"
        bpy.ops.preferences.addon_enable(module=name)
        assert hasattr(bpy.types, "VIEW3D_PT_kinect_capture")
    bpy.ops.preferences.addon_disable(module=name)
    print("INSTALL-OK", mod.__file__)
''')


def test_built_zip_installs_enables_and_unregisters(linux_zip, tmp_path):
    script = tmp_path / "install.py"
    script.write_text(INSTALL_SCRIPT)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(tmp_path / "user")
    proc = subprocess.run([sys.executable, str(script), "--", str(linux_zip)], capture_output=True, text=True,
                          env=env, cwd=tmp_path, timeout=600)
    assert "INSTALL-OK" in proc.stdout, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert str(tmp_path / "user") in proc.stdout
