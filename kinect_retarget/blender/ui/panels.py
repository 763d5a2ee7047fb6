"""The Kinect tab of the 3D viewport's sidebar: source, performers, calibration, recording and bake, takes.

Every ``draw()`` only lays out properties, operators and labels (their
descriptions are the tooltips); a test runs each one against a recording
stand-in for ``layout`` and checks every property and operator it names exists.
"""

from __future__ import annotations

from pathlib import Path

import bpy

from ...core.pipeline import region_drives
from ..capture import session as live
from ..capture.extensions import action_players, coach_of
from . import prefs
from .operators import DEVICE_CACHE
from .settings import active_slot, active_take, kinect_settings

CATEGORY = "Kinect"


class _KinectPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY

    @classmethod
    def poll(cls, context):
        return context.scene is not None and getattr(context.scene, "kinect", None) is not None


class KINECT_UL_slots(bpy.types.UIList):
    """Performer slots: slot number, armature, the body bound to it and its overlay toggle"""

    bl_idname = "KINECT_UL_slots"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"{index + 1}")
        row.prop(item, "armature", text="", emboss=False, icon="ARMATURE_DATA")
        session = live.active_session()
        body = session.slot_body_ids()[index] if session is not None and index < session.binder.n_slots else None
        row.label(text=f"body {body}" if body else "free")
        row.prop(item, "show_overlay", text="", icon="HIDE_OFF" if item.show_overlay else "HIDE_ON", emboss=False)


class KINECT_UL_takes(bpy.types.UIList):
    """Recorded takes: name, frame count and length"""

    bl_idname = "KINECT_UL_takes"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "name", text="", emboss=False, icon="FILE_MOVIE")
        row.label(text=f"{item.frames} fr, {item.duration:.1f} s")


def action_status_lines(session) -> list[str]:
    """One line per action-driven slot: the recognised label and its confidence, or 'waiting'."""
    return [f"performer {slot + 1}: {player.status()}" for slot, player in sorted(action_players(session).items())]


class VIEW3D_PT_kinect_capture(_KinectPanel, bpy.types.Panel):
    """Where the bodies come from, and the live capture's status"""

    bl_idname = "VIEW3D_PT_kinect_capture"
    bl_label = "Kinect Capture"

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        layout.prop(settings, "source")
        if settings.source == "replay":
            layout.prop(settings, "replay_path")
            row = layout.row()
            row.prop(settings, "replay_speed")
            row.prop(settings, "replay_loop")
        elif settings.source == "tcp":
            layout.prop(settings, "network_address")
            preferences = prefs.get(context)
            if hasattr(preferences, "bl_rna"):  # the token lives in the preferences, never in the .blend
                layout.prop(preferences, "network_token")
            else:
                layout.label(text="Bridge token: set it in the add-on preferences", icon="LOCKED")
        box = layout.box()
        row = box.row()
        row.label(text="Devices", icon="OUTLINER_DATA_CAMERA")
        row.operator("kinect.refresh_devices", text="", icon="FILE_REFRESH")
        if not DEVICE_CACHE:
            box.label(text="none listed yet: press refresh")
        for device in DEVICE_CACHE:
            missing = device.get("missing") or []
            box.label(text=device.get("name", "?"), icon="ERROR" if missing else "CHECKMARK")
            for need in missing:
                box.label(text=f"    needs {need}")
        layout.prop(settings, "release_after")
        session = live.active_session()
        if session is None:
            row = layout.row(align=True)
            row.operator("kinect.start_capture", icon="PLAY")
            row.operator("kinect.try_sample", icon="ARMATURE_DATA")
            if live.last_failure():
                layout.label(text=live.last_failure(), icon="ERROR")
            return
        layout.operator("kinect.stop_capture", icon="PAUSE")
        stats = session.stats
        col = layout.column(align=True)
        col.label(text=stats.status)
        col.label(text=f"{stats.fps_in:.0f} fps in, {stats.fps_applied:.0f} fps applied")
        col.label(text="latency " + ("–" if stats.latency_ms != stats.latency_ms else f"{stats.latency_ms:.0f} ms"))
        col.label(text=f"{stats.bodies} bodies, {stats.dropped} dropped")
        if stats.source_status:
            col.label(text=stats.source_status, icon="LINKED")
        col.label(text=stats.fault_counts())
        if stats.last_error:
            col.label(text=stats.last_error, icon="ERROR")
        for fault in session.fault_lines()[-4:]:
            col.label(text=fault, icon="ERROR")
        for feedback in session.feedback.values():
            col.label(text=feedback, icon="INFO")
        for line in action_status_lines(session):
            col.label(text=line, icon="ARMATURE_DATA")
        coach = coach_of(session)
        if coach is not None:
            col.label(text=coach.status_lines()[0] + f" — {coach.hint}", icon="USER")


class VIEW3D_PT_kinect_performers(_KinectPanel, bpy.types.Panel):
    """The performer slots: which armature each tracked body drives, and how"""

    bl_idname = "VIEW3D_PT_kinect_performers"
    bl_label = "Performers"

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        row = layout.row()
        row.template_list("KINECT_UL_slots", "", settings, "slots", settings, "active_slot", rows=3)
        col = row.column(align=True)
        col.operator("kinect.slot_add", text="", icon="ADD")
        col.operator("kinect.slot_remove", text="", icon="REMOVE")
        if not settings.slots:
            layout.label(text="Add a performer, then pick its armature")
            return
        slot = active_slot(settings)
        layout.prop(slot, "armature")
        layout.prop(slot, "preset")
        layout.prop(slot, "mirror")
        col = layout.column(heading="Smoothing")
        col.prop(slot, "use_smoothing")
        sub = col.column()
        sub.active = slot.use_smoothing
        sub.prop(slot, "smoothing")
        sub.prop(slot, "smoothing_strength")
        layout.prop(slot, "use_turning")
        sub = layout.column()
        sub.active = slot.use_turning
        sub.prop(slot, "torso_drive")
        layout.prop(slot, "face_drive")
        col = layout.column(align=True)
        col.scale_y = 0.8
        for line in region_drives(slot.torso_drive if slot.use_turning else "pelvis", slot.face_drive):
            col.label(text=line)
        col = layout.column(heading="Root")
        col.prop(slot, "use_root")
        sub = col.column()
        sub.active = slot.use_root
        sub.prop(slot, "root_scale")
        sub.prop(slot, "lock_horizontal")
        col = layout.column(heading="IK")
        col.prop(slot, "use_ik")
        sub = col.column()
        sub.active = slot.use_ik
        row = sub.row(align=True)
        row.prop(slot, "ik_arms", toggle=True)
        row.prop(slot, "ik_legs", toggle=True)
        row.prop(slot, "ik_spine", toggle=True)
        sub.prop(slot, "ik_influence")
        layout.prop(slot, "show_overlay")
        row = layout.row(align=True)
        row.operator("kinect.reset_rest", icon="ARMATURE_DATA")
        row.operator("kinect.remove_ik", icon="CONSTRAINT_BONE")


class VIEW3D_PT_kinect_calibration(_KinectPanel, bpy.types.Panel):
    """Calibrate each performer: stand in a T-pose facing the sensor, or record a slow turn on the spot"""

    bl_idname = "VIEW3D_PT_kinect_calibration"
    bl_label = "Calibration"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        row = layout.row(align=True)
        row.operator("kinect.calibrate", text="T-pose").mode = "tpose"
        row.operator("kinect.calibrate", text="From Turn").mode = "turn"
        if not settings.slots:
            return
        slot = active_slot(settings)
        col = layout.column(align=True)
        col.prop(slot, "shoulder_width")
        col.prop(slot, "hip_width")
        col.prop(slot, "performer_hip_height")
        col.prop(slot, "turn_low")
        col.prop(slot, "turn_high")
        layout.label(text="Limb lengths (T-pose)")
        grid = layout.grid_flow(row_major=True, columns=2, align=True)
        for side in ("l", "r"):
            for segment in ("upper_arm", "forearm", "thigh", "shin"):
                grid.prop(slot, f"{segment}_{side}")
        layout.prop(slot, "spine_length")
        layout.prop(slot, "ik_calibrated_reach")


class VIEW3D_PT_kinect_record(_KinectPanel, bpy.types.Panel):
    """Record the live capture to a take and bake takes to Actions"""

    bl_idname = "VIEW3D_PT_kinect_record"
    bl_label = "Record & Bake"

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        session = live.active_session()
        row = layout.row()
        row.enabled = session is not None
        recording = session is not None and (session.recording or session.countdown_active)
        row.operator("kinect.record", text="Stop Recording" if recording else "Record",
                     icon="SNAP_FACE" if recording else "REC", depress=recording)
        if session is not None and session.countdown_active:
            layout.label(text=f"recording in {session.countdown_left():.0f} s", icon="TIME")
        row = layout.row()
        row.prop(settings, "countdown")
        row.prop(settings, "use_gesture")
        layout.separator()
        layout.prop(settings, "bake_mode")
        layout.prop(settings, "latency_offset_ms")
        row = layout.row()
        row.prop(settings, "bake_push_nla")
        row.prop(settings, "bake_reduce")
        sub = layout.row()
        sub.active = settings.bake_reduce
        sub.prop(settings, "bake_tolerance_deg")
        layout.operator("kinect.bake", icon="ACTION")


class VIEW3D_PT_kinect_takes(_KinectPanel, bpy.types.Panel):
    """Recorded takes: name, trim, scrub on the rigs without baking, re-bake, recover after a crash"""

    bl_idname = "VIEW3D_PT_kinect_takes"
    bl_label = "Takes"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        row = layout.row()
        row.template_list("KINECT_UL_takes", "", settings, "takes", settings, "active_take", rows=3)
        col = row.column(align=True)
        col.operator("kinect.refresh_takes", text="", icon="FILE_REFRESH")
        col.operator("kinect.recover_take", text="", icon="RECOVER_LAST")
        if not settings.takes:
            layout.label(text="No takes yet: record one or refresh")
            return
        take = active_take(settings)
        row = layout.row(align=True)
        row.prop(take, "name")
        row.operator("kinect.rename_take", text="", icon="FILE_TICK")
        if Path(bpy.path.abspath(take.filepath)).stem != take.name:
            layout.label(text="Display name only until Rename Take File", icon="INFO")
        layout.prop(take, "filepath")
        row = layout.row(align=True)
        row.prop(take, "trim_start")
        row.prop(take, "trim_end")
        layout.prop(settings, "scrub_time", slider=True)
        layout.operator("kinect.bake", text="Re-bake Take", icon="ACTION").filepath = take.filepath


classes = (KINECT_UL_slots, KINECT_UL_takes, VIEW3D_PT_kinect_capture, VIEW3D_PT_kinect_performers, VIEW3D_PT_kinect_calibration,
           VIEW3D_PT_kinect_record, VIEW3D_PT_kinect_takes)


# Register in order, unregister in reverse (Blender's own helper).
register, unregister = bpy.utils.register_classes_factory(classes)
