"""The built linux-x64 extension zip installs into a fresh user folder, enables, registers and unregisters."""

from __future__ import annotations

import fcntl
import json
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
    dist.mkdir(parents=True, exist_ok=True)
    # `make test` runs the 4.5 and 5.0 suites at once: the first to get here builds, the other waits and reuses.
    with open(dist / ".lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        zips = list(dist.glob("*linux_x64.zip"))
        if not zips or zips[0].stat().st_mtime < _newest_source_mtime():
            proc = subprocess.run([str(BUILD_PY), str(REPO / "tools" / "build_extension.py"), "--dist", str(dist),
                                   "--platform", "linux-x64", "--quiet"], capture_output=True, text=True, timeout=1800)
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


PRODUCT_SCRIPT = textwrap.dedent('''
    import importlib.util, json, os, sys, time
    from pathlib import Path
    import bpy

    zip_path, user, checkout, report = sys.argv[-4:]
    # The checkout is not importable: only the installed extension can answer.
    assert importlib.util.find_spec("kinect_retarget") is None, "the checkout's package is importable"
    assert not any(Path(p or ".").resolve() == Path(checkout) for p in sys.path), "the checkout is on sys.path"

    def listing():
        return sorted(str(p.relative_to(user)) for p in Path(user).rglob("*") if p.is_file() and "__pycache__" not in p.parts)

    bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default", enable_on_install=True)
    name = "bl_ext.user_default.kinect_retarget"
    mod = sys.modules[name]
    assert mod.__file__.startswith(user), mod.__file__
    assert bpy.context.preferences.addons[name].preferences is not None, "the preferences are not registered"
    fresh = listing()
    objects_before = sorted(o.name for o in bpy.data.objects)

    result = mod.self_test(report)
    print(json.dumps(result, indent=1))
    assert sorted(o.name for o in bpy.data.objects) == objects_before, "the check left objects behind"

    from importlib import import_module
    live = import_module(name + ".blender.capture.session")
    scene = bpy.context.scene
    for obj in list(bpy.data.objects):
        bpy.data.objects.remove(obj)  # a new user's empty scene: the sample brings the mannequin
    assert bpy.ops.kinect.try_sample() == {"FINISHED"}
    session = live.active_session()
    arm = scene.kinect.slots[0].armature
    rest = [tuple(pb.rotation_quaternion) for pb in arm.pose.bones]
    for _ in range(30):
        session.tick()
        time.sleep(1 / 30)
    moved = sum(tuple(pb.rotation_quaternion) != q for pb, q in zip(arm.pose.bones, rest))
    live.stop_active("test over")
    print("SAMPLE", arm.name, moved)
    after = listing()  # before disabling: disabling removes the wheels' site-packages
    print("NEW-FILES", json.dumps(sorted(set(after) - set(fresh))))
    print("GONE-FILES", json.dumps(sorted(set(fresh) - set(after))))
    bpy.ops.preferences.addon_disable(module=name)
''')

README_USER_FILES = ()
"""Files the check and the sample may add to the user folders (README, Install): none."""


def test_installed_zip_passes_its_own_check_and_plays_the_sample(linux_zip, tmp_path):
    """The product path: the zip installed into a fresh user folder, run from outside the checkout."""
    script = tmp_path / "product.py"
    script.write_text(PRODUCT_SCRIPT)
    user, elsewhere, report = tmp_path / "user", tmp_path / "elsewhere", tmp_path / "report.json"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(user)
    # A temporary folder of its own: the other Blender version's suite runs the same check at the same time.
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    env["TMPDIR"] = str(scratch)
    proc = subprocess.run([sys.executable, str(script), "--", str(linux_zip), str(user), str(REPO), str(report)],
                          capture_output=True, text=True, env=env, cwd=elsewhere, timeout=900)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    rep = json.loads(report.read_text())
    assert rep["package"].startswith(str(user)), rep["package"]
    assert [s["name"] for s in rep["steps"]] == ["Reader and live capture", "Bake and BVH export", "Coach trainers",
                                                 "Action model and retraining", "Device list"]
    failed = [f"{s['name']}: {s['message']}" for s in rep["steps"] if not s["passed"]]
    assert failed == [] and rep["passed"], failed
    # The button's pieces (one per timer event): the bakes and trainers at most bake_chunk frames a piece,
    # the retraining waited for over several events.
    steps = {s["name"]: s for s in rep["steps"]}
    assert steps["Reader and live capture"]["events"] > 30
    assert steps["Bake and BVH export"]["events"] > 10
    assert steps["Coach trainers"]["events"] > 7 * 10 and 0 < steps["Coach trainers"]["max_frames"] <= rep["bake_chunk"]
    assert steps["Action model and retraining"]["events"] > 1
    assert "7 bundled exercises" in rep["steps"][2]["message"]
    sample = next(line for line in proc.stdout.splitlines() if line.startswith("SAMPLE "))
    assert sample.split()[1] == "Mannequin" and int(sample.split()[2]) > 0, sample
    new = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("NEW-FILES "))[10:])
    gone = json.loads(next(line for line in proc.stdout.splitlines() if line.startswith("GONE-FILES "))[11:])
    assert set(new) <= set(README_USER_FILES) and gone == [], (new, gone)
    assert not list(scratch.glob("kinect_selftest_*")), "the check left its temporary folder"


def test_preferences_belong_to_the_add_on_module():
    """The preferences' ``bl_idname`` is the add-on's own module name, however deep ``prefs`` sits."""
    import ast

    source = (REPO / "kinect_retarget" / "blender" / "ui" / "prefs.py").read_text()
    tree = ast.parse(source)
    expr = next(n.value for n in tree.body if isinstance(n, ast.Assign) and n.targets[0].id == "ADDON_PACKAGE")
    for package in ("kinect_retarget.blender.ui", "bl_ext.user_default.kinect_retarget.blender.ui"):
        value = eval(compile(ast.Expression(expr), "prefs", "eval"), {"__package__": package})
        assert value == package.removesuffix(".blender.ui"), value
