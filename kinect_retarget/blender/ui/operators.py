"""The Kinect sidebar's operators: thin shells that read settings, call one function and report.

Start Capture is modal: it owns a window timer and calls
``CaptureSession.tick()`` on each TIMER event; everything else lives in
``session`` and ``takebake``. No undo step is pushed per tick; ending a
recording or a bake makes exactly one.
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import EnumProperty, StringProperty

from ...errors import KinectRetargetError
from ...io.krec import recover_takes
from ..capture import session as live
from ..capture.reader import list_devices
from ..rig.driver import remove_ik
from ..rig.pose import reset_to_rest
from . import overlay, prefs, selftest
from .settings import (active_take, active_take_path, add_take_to_browser, bake_from_settings, calibrate,
                       ensure_slots, kinect_settings, rename_take, scan_take_folder, session_from_scene)

TICK_SECONDS = 1.0 / 60.0
_TIMERS: list = []
"""Window timers of running Start Capture operators, so unregistering removes any left behind."""
DEVICE_CACHE: list[dict] = []
"""What ``kinect.refresh_devices`` found: dicts with ``name``, ``source``, ``missing`` (list of str)."""


def _push_undo(message: str) -> None:
    """One undo step (only where a window exists: background mode has no undo stack to push to)."""
    if bpy.context.window is not None and bpy.ops.ed.undo_push.poll():
        bpy.ops.ed.undo_push(message=message)


def _report_error(op, error: Exception) -> set[str]:
    op.report({"ERROR"}, str(error))
    return {"CANCELLED"}


# ---------------------------------------------------------------- capture


class KINECT_OT_start_capture(bpy.types.Operator):
    """Start reading bodies from the chosen source and drive the performers' armatures live (ESC stops)"""

    bl_idname = "kinect.start_capture"
    bl_label = "Start Capture"

    _timer = None

    @classmethod
    def poll(cls, context):
        return live.active_session() is None and context.scene is not None

    def execute(self, context):
        try:
            session = session_from_scene(context.scene, python=prefs.reader_python(context),
                                         take_dir=prefs.take_folder(context),
                                         osc_port=prefs.get(context).osc_port,
                                         token=prefs.network_token(context),
                                         silence_restart=prefs.get(context).reader_silence_restart)
            # With a UI the first ticks finish the start (no freeze while a sensor opens); headless, wait here.
            session.start(wait=bpy.app.background or context.window is None)
        except KinectRetargetError as e:
            return _report_error(self, e)
        live.set_active(session)
        wm = context.window_manager
        if bpy.app.background or context.window is None:
            # Background mode: no event loop, so timers never fire; the caller ticks the active session itself.
            self.report({"INFO"}, "capture started; tick the session directly (no window)")
            return {"FINISHED"}
        self._timer = wm.event_timer_add(TICK_SECONDS, window=context.window)
        _TIMERS.append(self._timer)
        wm.modal_handler_add(self)
        self.report({"INFO"}, "capture started (ESC or Stop ends it)")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        session = live.active_session()
        if session is None or not session.running:
            # Stopped from elsewhere: the Stop button, a file load, the add-on being disabled.
            reason = session.stats.status if session is not None else "capture stopped"
            return self._finish(context, reason)
        if event.type == "ESC":
            live.stop_active("ESC pressed")
            return self._finish(context, "capture stopped (ESC)")
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            session.tick()
        except Exception as e:  # tick turns the unexpected into a CaptureError; anything at all ends here
            message = str(e) if isinstance(e, KinectRetargetError) else f"{type(e).__name__}: {e}"
            live.fail_active(message if message.startswith("capture stopped") else f"capture stopped: {message}")
            self.report({"ERROR"}, live.last_failure())
            return self._finish(context, None)
        for message in session.take_events():
            self.report({"WARNING"}, message)
        if session.reader_failed:
            reason = session.reader_error() or "the reader failed"
            live.fail_active(f"capture stopped: {reason}")
            self.report({"ERROR"}, f"capture stopped: {reason}")
            return self._finish(context, None)
        _redraw(context)
        return {"PASS_THROUGH"}

    def cancel(self, context):
        live.stop_active("cancelled")
        self._remove_timer(context)

    def _finish(self, context, message):
        self._remove_timer(context)
        if message:
            self.report({"INFO"}, message)
        _redraw(context)
        return {"FINISHED"}

    def _remove_timer(self, context):
        if self._timer is not None:
            if self._timer in _TIMERS:
                _TIMERS.remove(self._timer)
                context.window_manager.event_timer_remove(self._timer)
            self._timer = None


def _redraw(context):
    screen = getattr(context, "screen", None)
    if screen is None:
        return
    for area in screen.areas:
        if area.type == "VIEW_3D":
            area.tag_redraw()


class KINECT_OT_stop_capture(bpy.types.Operator):
    """Stop the live capture; a take being recorded is closed and added to the take browser"""

    bl_idname = "kinect.stop_capture"
    bl_label = "Stop Capture"

    @classmethod
    def poll(cls, context):
        return live.active_session() is not None

    def execute(self, context):
        take = live.stop_active("stopped")
        if take is not None:
            add_take_to_browser(kinect_settings(context.scene), take)
            _push_undo("Kinect: record take")
            self.report({"INFO"}, f"take saved: {take}")
        return {"FINISHED"}


class KINECT_OT_record(bpy.types.Operator):
    """Start or stop recording the live capture to a take (every received frame, raw, crash-safe)"""

    bl_idname = "kinect.record"
    bl_label = "Record"

    @classmethod
    def poll(cls, context):
        return live.active_session() is not None

    def execute(self, context):
        session = live.active_session()
        try:
            if session.recording or session.countdown_active:
                take = session.stop_recording()
                if take is not None:
                    add_take_to_browser(kinect_settings(context.scene), take)
                    _push_undo("Kinect: record take")
                    self.report({"INFO"}, f"take saved: {take}")
                return {"FINISHED"}
            delay = 0.0 if bpy.app.background else float(kinect_settings(context.scene).countdown)
            session.schedule_recording(delay)
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, "recording" if delay == 0 else f"recording in {delay:.0f} s")
        return {"FINISHED"}


# ---------------------------------------------------------------- bake, calibrate, reset


class KINECT_OT_bake(bpy.types.Operator):
    """Bake a take onto every performer's armature: one Action each, keys at the scene's frame rate"""

    bl_idname = "kinect.bake"
    bl_label = "Bake Take"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Take", subtype="FILE_PATH",
                             description="Take to bake; empty = the active take of the take browser")

    def execute(self, context):
        settings = kinect_settings(context.scene)
        path = self.filepath or active_take_path(settings)
        if not path:
            self.report({"ERROR"}, "no take to bake: record one or pick one in the take browser")
            return {"CANCELLED"}
        try:
            strips: dict = {}  # performers driven by actions get NLA strips, not keys
            actions = bake_from_settings(context, Path(bpy.path.abspath(path)), strips_out=strips)
        except KinectRetargetError as e:
            return _report_error(self, e)
        rigs = [s.armature.name for s in settings.slots if s.armature is not None and s.armature.name in actions]
        extra = len(actions) - len(rigs)
        self.report({"INFO"}, f"baked {', '.join(actions[r].name for r in rigs)}"
                              + (f" and {extra} IK target Action(s)" if extra else "")
                              + "".join(f"; {len(v)} action strip(s) on {k}" for k, v in strips.items()))
        return {"FINISHED"}


class KINECT_OT_calibrate(bpy.types.Operator):
    """Calibrate each live performer: T-pose widths, hip height and σ, or turning thresholds from a take"""

    bl_idname = "kinect.calibrate"
    bl_label = "Calibrate"
    bl_options = {"REGISTER", "UNDO"}

    mode: EnumProperty(name="From", items=(
        ("tpose", "T-pose (live)", "Frontal shoulder/hip widths, hip height and σ from the last second of capture"),
        ("turn", "Recorded turn", "Facing/side-on thresholds from the active take (a slow turn on the spot)"),
    ), default="tpose")

    def execute(self, context):
        try:
            done = calibrate(context.scene, self.mode, live.active_session())
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"calibrated {done} performer(s)")
        return {"FINISHED"}


class KINECT_OT_reset_rest(bpy.types.Operator):
    """Put every performer's armature back in its rest pose (rotations and root location cleared)"""

    bl_idname = "kinect.reset_rest"
    bl_label = "Reset to Rest"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        count = 0
        for slot in kinect_settings(context.scene).slots:
            if slot.armature is not None:
                reset_to_rest(slot.armature)
                count += 1
        self.report({"INFO"}, f"{count} armature(s) reset to rest")
        return {"FINISHED"}


class KINECT_OT_remove_ik(bpy.types.Operator):
    """Remove the IK constraints and targets the add-on put on the performers' rigs (the rigs stay as they were)"""

    bl_idname = "kinect.remove_ik"
    bl_label = "Remove IK Set-up"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        removed = remove_ik([s.armature for s in kinect_settings(context.scene).slots if s.armature])
        if removed is None:
            self.report({"INFO"}, "nothing to remove: this build has no IK set-up")
        else:
            self.report({"INFO"}, f"removed the IK set-up from {removed} rig(s)")
        return {"FINISHED"}


class KINECT_OT_recover_take(bpy.types.Operator):
    """Recover takes left unfinished by a crash: every complete frame is kept, the take joins the browser"""

    bl_idname = "kinect.recover_take"
    bl_label = "Recover Take"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Take", subtype="FILE_PATH",
                             description="Take to recover; empty = every unfinished take in the take folder")

    def execute(self, context):
        try:
            paths = [Path(bpy.path.abspath(self.filepath))] if self.filepath else None
            recovered = recover_takes(prefs.take_folder(context), paths)
        except KinectRetargetError as e:
            return _report_error(self, e)
        for path, frames in recovered:
            add_take_to_browser(kinect_settings(context.scene), path)
        if not recovered:
            self.report({"INFO"}, "no unfinished take found")
        else:
            self.report({"INFO"}, "recovered " + ", ".join(f"{p.name} ({n} frames)" for p, n in recovered))
        return {"FINISHED"}


class KINECT_OT_rename_take(bpy.types.Operator):
    """Rename the active take's file on disk to the name typed in the take browser (never overwrites a take)"""

    bl_idname = "kinect.rename_take"
    bl_label = "Rename Take File"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and len(kinect_settings(context.scene).takes) > 0

    def execute(self, context):
        settings = kinect_settings(context.scene)
        entry = active_take(settings)
        try:
            path = rename_take(entry, entry.name)
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"take file is now {path.name}")
        return {"FINISHED"}


# ---------------------------------------------------------------- lists


class KINECT_OT_slot_add(bpy.types.Operator):
    """Add a performer slot (at most six); the selected armature fills it"""

    bl_idname = "kinect.slot_add"
    bl_label = "Add Performer"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and len(kinect_settings(context.scene).slots) < 6

    def execute(self, context):
        settings = kinect_settings(context.scene)
        slot = settings.slots.add()
        p = prefs.get(context)
        slot.preset, slot.smoothing = p.default_preset, p.default_smoothing
        obj = context.active_object
        if obj is not None and obj.type == "ARMATURE":
            slot.armature = obj
        settings.active_slot = len(settings.slots) - 1
        return {"FINISHED"}


class KINECT_OT_slot_remove(bpy.types.Operator):
    """Remove the active performer slot"""

    bl_idname = "kinect.slot_remove"
    bl_label = "Remove Performer"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and len(kinect_settings(context.scene).slots) > 0 and live.active_session() is None

    def execute(self, context):
        settings = kinect_settings(context.scene)
        settings.slots.remove(settings.active_slot)
        settings.active_slot = max(0, min(settings.active_slot, len(settings.slots) - 1))
        overlay.sync(context.scene)
        return {"FINISHED"}


class KINECT_OT_refresh_devices(bpy.types.Operator):
    """Look for plugged-in sensors and what each still needs (SDK, driver, permission)"""

    bl_idname = "kinect.refresh_devices"
    bl_label = "Refresh Devices"

    def execute(self, context):
        DEVICE_CACHE[:] = list_devices()
        self.report({"INFO"}, f"{len(DEVICE_CACHE)} device(s) found")
        return {"FINISHED"}


class KINECT_OT_refresh_takes(bpy.types.Operator):
    """List the takes in the take folder in the take browser"""

    bl_idname = "kinect.refresh_takes"
    bl_label = "Refresh Takes"

    def execute(self, context):
        try:
            count = scan_take_folder(kinect_settings(context.scene), prefs.take_folder(context))
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"{count} take(s)")
        return {"FINISHED"}


# ---------------------------------------------------------------- first steps: the sample, the installation check


def _scene_armatures(scene) -> list:
    return [o for o in scene.objects if o.type == "ARMATURE"]


class KINECT_OT_try_sample(bpy.types.Operator):
    """Play the bundled sample take on the selected armature (or on the bundled mannequin when the scene has
    none), looping: motion without a sensor"""

    bl_idname = "kinect.try_sample"
    bl_label = "Try the Sample"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return live.active_session() is None and context.scene is not None

    def execute(self, context):
        scene = context.scene
        settings = kinect_settings(scene)
        if not selftest.SAMPLE_TAKE.is_file():
            self.report({"ERROR"}, f"the sample take {selftest.SAMPLE_TAKE} is not installed; reinstall the extension")
            return {"CANCELLED"}
        obj = context.active_object if context.active_object is not None \
            and context.active_object.type == "ARMATURE" else None
        if obj is None and settings.slots and settings.slots[0].armature is not None:
            obj = settings.slots[0].armature
        if obj is None:
            found = _scene_armatures(scene)
            try:
                obj = found[0] if found else selftest.add_mannequin(scene)
            except OSError as e:
                return _report_error(self, e)
        ensure_slots(settings, 1)
        settings.slots[0].armature = obj
        settings.active_slot = 0
        settings.source = "replay"
        settings.replay_path = str(selftest.SAMPLE_TAKE)
        settings.replay_loop = True
        result = bpy.ops.kinect.start_capture("INVOKE_DEFAULT" if context.window is not None else "EXEC_DEFAULT")
        if "CANCELLED" in result:
            return {"CANCELLED"}
        self.report({"INFO"}, f"playing the sample take on {obj.name}")
        return {"FINISHED"}


CHECK = selftest.CHECK


class KINECT_OT_check_installation(bpy.types.Operator):
    """Run every part of the add-on once on the bundled data (reader, capture, bake, export, coach, actions,
    devices) and show what works; nothing is left in the scene or on disk"""

    bl_idname = "kinect.check_installation"
    bl_label = "Check Installation"

    _timer = None
    _steps = None

    @classmethod
    def poll(cls, context):
        return not CHECK["running"] and live.active_session() is None

    def execute(self, context):  # no window (background): the whole check at once
        CHECK.update(running=True, done=0, results=[], report=None)
        try:
            CHECK["results"] = selftest.run_steps(context.scene)
        finally:
            CHECK["running"] = False
        return self._finish(context)

    def invoke(self, context, event):
        if context.window is None:
            return self.execute(context)
        CHECK.update(running=True, done=0, results=[], report=None)
        self._steps = selftest.steps(context.scene)
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.05, window=context.window)
        _TIMERS.append(self._timer)
        wm.modal_handler_add(self)
        wm.progress_begin(0, len(selftest.STEPS))
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            result = next(self._steps)
        except StopIteration:
            self._remove_timer(context)
            return self._finish(context)
        if isinstance(result, selftest.StepResult):  # else a bounded piece of a step (``selftest.Work``)
            CHECK["results"].append(result)
            CHECK["done"] = len(CHECK["results"])
            context.window_manager.progress_update(CHECK["done"])
        _redraw_preferences(context)
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        if self._steps is not None:
            self._steps.close()
        self._remove_timer(context)
        CHECK["running"] = False

    def _remove_timer(self, context):
        context.window_manager.progress_end()
        if self._timer is not None and self._timer in _TIMERS:
            _TIMERS.remove(self._timer)
            context.window_manager.event_timer_remove(self._timer)
        self._timer = None

    def _finish(self, context):
        CHECK["running"] = False
        rep = selftest.report(CHECK["results"])
        CHECK["report"] = rep
        failed = [s["name"] for s in rep["steps"] if not s["passed"]]
        if failed:
            self.report({"WARNING"}, f"installation check: {', '.join(failed)} failed (see the preferences)")
        else:
            self.report({"INFO"}, "installation check: every step passed")
        _redraw_preferences(context)
        return {"FINISHED"}


def _redraw_preferences(context):
    for window in context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "PREFERENCES":
                area.tag_redraw()


class KINECT_OT_copy_check_report(bpy.types.Operator):
    """Copy the installation check's report to the clipboard, for a bug report"""

    bl_idname = "kinect.copy_check_report"
    bl_label = "Copy Report"

    @classmethod
    def poll(cls, context):
        return CHECK["report"] is not None

    def execute(self, context):
        context.window_manager.clipboard = selftest.report_text(CHECK["report"])
        self.report({"INFO"}, "installation report copied")
        return {"FINISHED"}


classes = (
    KINECT_OT_try_sample, KINECT_OT_check_installation, KINECT_OT_copy_check_report,
    KINECT_OT_start_capture, KINECT_OT_stop_capture, KINECT_OT_record, KINECT_OT_bake, KINECT_OT_calibrate,
    KINECT_OT_reset_rest, KINECT_OT_remove_ik, KINECT_OT_recover_take, KINECT_OT_rename_take, KINECT_OT_slot_add,
    KINECT_OT_slot_remove, KINECT_OT_refresh_devices, KINECT_OT_refresh_takes,
)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister():
    wm = bpy.context.window_manager
    while _TIMERS:
        timer = _TIMERS.pop()
        if wm is not None:
            wm.event_timer_remove(timer)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
