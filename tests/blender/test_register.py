"""Registering and unregistering twice leaves no class, property, handler, timer, draw handler or thread behind."""

from __future__ import annotations

import subprocess
import sys
import threading

import pytest

bpy = pytest.importorskip("bpy")

import kinect_retarget  # noqa: E402
from kinect_retarget.blender.ui import operators  # noqa: E402
from kinect_retarget.blender.ui import overlay  # noqa: E402
from kinect_retarget.blender import registration  # noqa: E402
from kinect_retarget.blender.capture import session as live  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from tests.conftest import REPO  # noqa: E402


def _handler_names():
    out = []
    for name in dir(bpy.app.handlers):
        handlers = getattr(bpy.app.handlers, name)
        if isinstance(handlers, list):
            out += [f"{name}:{getattr(fn, '__module__', '')}.{getattr(fn, '__name__', '')}" for fn in handlers]
    return sorted(out)


def _ours(names):
    return [n for n in names if "kinect_retarget" in n]


def test_register_unregister_twice_leaves_nothing():
    threads_before = set(threading.enumerate())
    classes = registration.registered_classes()
    assert len(classes) >= 20
    for _ in range(2):
        kinect_retarget.register()
        for cls in classes:
            assert cls.is_registered, cls.__name__
        assert hasattr(bpy.types, "KINECT_OT_start_capture") and hasattr(bpy.types, "VIEW3D_PT_kinect_capture")
        assert hasattr(bpy.types.Scene, "kinect")
        assert len(_ours(_handler_names())) == 2  # load_pre and load_post, once each
        # Switch an overlay on: a draw handler appears; the unregister must remove it.
        slot = bpy.context.scene.kinect.slots.add()
        slot.show_overlay = True
        assert overlay.is_drawing()
        kinect_retarget.unregister()
        for cls in classes:
            assert not cls.is_registered, cls.__name__
        assert not hasattr(bpy.types, "KINECT_OT_start_capture") and not hasattr(bpy.types, "VIEW3D_PT_kinect_capture")
        assert not hasattr(bpy.types.Scene, "kinect")
        assert _ours(_handler_names()) == []
        assert not overlay.is_drawing()
        assert live.active_session() is None
        assert operators._TIMERS == []
    assert set(threading.enumerate()) <= threads_before


def test_unregister_removes_a_timer_left_by_a_running_start_capture():
    kinect_retarget.register()
    wm = bpy.context.window_manager
    timer = wm.event_timer_add(0.5, window=bpy.context.window_manager.windows[0])
    operators._TIMERS.append(timer)  # what a modal Start Capture holds while it runs
    kinect_retarget.unregister()
    assert operators._TIMERS == []


def test_overlay_costs_nothing_when_off():
    kinect_retarget.register()
    try:
        settings = bpy.context.scene.kinect
        a, b = settings.slots.add(), settings.slots.add()
        assert not overlay.is_drawing()
        a.show_overlay = True
        b.show_overlay = True
        assert overlay.is_drawing()
        a.show_overlay = False
        assert overlay.is_drawing()
        b.show_overlay = False
        assert not overlay.is_drawing()
    finally:
        kinect_retarget.unregister()


def test_file_load_stops_the_capture_and_clears_the_overlay():
    kinect_retarget.register()
    try:
        session = live_session([], reader_args=["--source", "replay"])
        live.set_active(session)
        bpy.context.scene.kinect.slots.add().show_overlay = True
        assert overlay.is_drawing()
        bpy.ops.wm.read_factory_settings(use_empty=True)  # runs load_pre
        assert live.active_session() is None
        assert session.stats.status.startswith("stopped (a file was loaded")
        assert not overlay.is_drawing()
    finally:
        kinect_retarget.unregister()


def test_overlay_geometry_colours_by_state():
    import numpy as np

    from kinect_retarget.core.skeleton import J

    p = np.random.default_rng(1).normal(size=(25, 3))
    s = np.full(25, 2, dtype=np.int8)
    s[J["ElbowLeft"]] = 1
    p[J["HandRight"]] = np.nan
    line_pos, line_col, point_pos, point_col = overlay.overlay_geometry(p, s)
    # 24 bones, minus the two touching HandRight (WristRight-HandRight, HandRight-HandTipRight).
    assert len(line_pos) == 2 * 22 and len(point_pos) == 24
    assert np.isfinite(line_pos).all()
    yellow = np.array(overlay.STATE_COLOURS[1], dtype=np.float32)
    # The bones ShoulderLeft-ElbowLeft and ElbowLeft-WristLeft take the inferred elbow's colour.
    assert (np.all(line_col == yellow, axis=1)).sum() == 2 * 2


def test_a_script_that_enables_the_add_on_and_just_ends_exits():
    """Blender 4.5 as a module hangs at interpreter exit while a Python handler is registered: the add-on
    unregisters itself at exit. The timeout only stops a hung process (it was hung for ever before)."""
    code = ("import bpy, kinect_retarget\n"
            "kinect_retarget.register()\n"
            "assert bpy.types.Scene.kinect is not None\n"
            "print('enabled', flush=True)\n")
    try:
        proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.fail("the process never ended after enabling the add-on")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "enabled" in proc.stdout
    assert "could not unregister" not in proc.stdout
