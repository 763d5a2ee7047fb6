"""Viewport overlay of each performer's raw skeleton, joints coloured by tracking state.

Costs nothing when off: the draw handler exists only while at least one slot
has its overlay switched on (``sync()`` adds or removes it). Shaders are made
on the first draw, never at import or register time, because in background
mode ``gpu.shader.from_builtin`` raises ``SystemError``. The overlay never
shows in renders; it draws what the live session last received.
"""

from __future__ import annotations

import bpy
import numpy as np

from ...core.skeleton import CANONICAL, INFERRED, NOT_TRACKED, TRACKED
from ..capture.session import active_session
from .settings import kinect_settings

STATE_COLOURS = {
    TRACKED: (0.2, 0.9, 0.3, 1.0),
    INFERRED: (1.0, 0.8, 0.1, 1.0),
    NOT_TRACKED: (0.9, 0.2, 0.2, 1.0),
}
_BONES = np.array([(c, p) for c, p in enumerate(CANONICAL.parents) if p >= 0], dtype=np.intp)  # (24, 2)

_handle = None
_shader = None


def overlay_geometry(positions: np.ndarray, states: np.ndarray, joint_colours: np.ndarray | None = None):
    """Line and point buffers for one skeleton.

    ``positions (25, 3)`` Blender world metres, ``states (25,)``. Returns
    ``(line_pos (2N, 3), line_col (2N, 4), point_pos (M, 3), point_col (M, 4))``
    float32; joints with non-finite positions are left out, and so are bones
    touching them. A bone takes the colour of its less reliable end, or,
    with ``joint_colours (25, 4)`` (coach mode: deviation green→red), the
    colour of the joint it ends at.
    """
    p = np.asarray(positions, dtype=np.float32)
    s = np.asarray(states)
    ok = np.isfinite(p).all(axis=1)
    colour = np.array([STATE_COLOURS.get(int(v), STATE_COLOURS[NOT_TRACKED]) for v in s], dtype=np.float32)
    bones = _BONES[ok[_BONES[:, 0]] & ok[_BONES[:, 1]]]
    worse = np.where(s[bones[:, 0]] <= s[bones[:, 1]], bones[:, 0], bones[:, 1])
    line_pos = p[bones.reshape(-1)]
    if joint_colours is not None:
        colour = np.asarray(joint_colours, dtype=np.float32)
        worse = bones[:, 0]  # the child joint: the bone ending there
    line_col = np.repeat(colour[worse], 2, axis=0)
    return line_pos, line_col, p[ok], colour[ok]


def _wanted(scene) -> bool:
    settings = kinect_settings(scene)
    return settings is not None and any(slot.show_overlay for slot in settings.slots)


def sync(scene=None) -> None:
    """Add the draw handler when any slot shows its overlay, remove it when none does."""
    global _handle
    scene = scene if scene is not None else getattr(bpy.context, "scene", None)
    want = _wanted(scene)
    if want and _handle is None:
        _handle = bpy.types.SpaceView3D.draw_handler_add(_draw, (), "WINDOW", "POST_VIEW")
    elif not want and _handle is not None:
        remove()


def remove() -> None:
    """Remove the draw handler (unregister, file load)."""
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, "WINDOW")
        _handle = None


def is_drawing() -> bool:
    """Whether a draw handler is registered (tests check it is gone when every overlay is off)."""
    return _handle is not None


def _get_shader():
    global _shader
    if _shader is None:
        import gpu  # here, not at import: background mode has no GPU

        _shader = gpu.shader.from_builtin("SMOOTH_COLOR")
    return _shader


def _draw() -> None:
    session = active_session()
    settings = kinect_settings(bpy.context.scene)
    if session is None or settings is None:
        return
    slots = settings.slots
    import gpu
    from gpu_extras.batch import batch_for_shader

    shader = _get_shader()
    gpu.state.line_width_set(2.0)
    gpu.state.point_size_set(6.0)
    for perf in session.performers:
        if perf.index >= len(slots) or not slots[perf.index].show_overlay or perf.raw_world is None:
            continue
        line_pos, line_col, point_pos, point_col = overlay_geometry(
            perf.raw_world, perf.raw_states, session.joint_colours(perf.index))
        if len(line_pos):
            batch_for_shader(shader, "LINES", {"pos": line_pos, "color": line_col}).draw(shader)
        if len(point_pos):
            batch_for_shader(shader, "POINTS", {"pos": point_pos, "color": point_col}).draw(shader)
    gpu.state.line_width_set(1.0)
    gpu.state.point_size_set(1.0)
