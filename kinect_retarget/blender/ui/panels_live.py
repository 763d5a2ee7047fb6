"""Sidebar panels of action-driven rigs (label → Action map, teaching) and coach mode (exercise, trainer, scores).

Like ``panels``: every ``draw()`` only lays out properties, operators and
labels; the live numbers come from the running session.
"""

from __future__ import annotations

import bpy

from ..capture import session as live
from ..capture.extensions import coach_of, teaching
from .panels import _KinectPanel, action_status_lines
from .settings import active_slot, kinect_settings


class KINECT_UL_action_map(bpy.types.UIList):
    """Action label → Action of the rig, looping or not"""

    bl_idname = "KINECT_UL_action_map"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.prop(item, "label", text="", emboss=False)
        row.prop(item, "action", text="", icon="ACTION")
        row.prop(item, "loop", text="", icon="FILE_REFRESH")


class VIEW3D_PT_kinect_actions(_KinectPanel, bpy.types.Panel):
    """Drive a rig with recognised actions: each label plays one of its Actions (non-humanoid characters)"""

    bl_idname = "VIEW3D_PT_kinect_actions"
    bl_label = "Actions"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        if not settings.slots:
            layout.label(text="Add a performer first")
            return
        slot = active_slot(settings)
        layout.prop(slot, "mode", expand=True)
        session = live.active_session()
        if slot.mode == "actions":
            layout.prop(slot, "action_model")
            row = layout.row()
            row.template_list("KINECT_UL_action_map", "", slot, "action_map", slot, "active_action_map", rows=3)
            col = row.column(align=True)
            col.operator("kinect.action_map_add", text="", icon="ADD")
            col.operator("kinect.action_map_remove", text="", icon="REMOVE")
            if slot.action_map:
                item = slot.action_map[min(slot.active_action_map, len(slot.action_map) - 1)]
                row = layout.row(align=True)
                row.prop(item, "blend_in")
                row.prop(item, "blend_out")
            layout.prop(slot, "idle_action")
        if session is not None:
            for line in action_status_lines(session):
                layout.label(text=line, icon="ARMATURE_DATA")
        box = layout.box()
        box.label(text="Teach an action", icon="REC")
        box.prop(settings, "teach_label")
        box.prop(settings, "teach_seconds")
        taught = teaching(session)
        row = box.row()
        row.enabled = session is not None and not taught
        row.operator("kinect.teach_record", icon="REC")
        if taught:
            box.label(text=f"recording {taught.label!r}…", icon="TIME")
        row = box.row()
        row.prop(settings, "teach_include_bundled")
        row.operator("kinect.teach_train", icon="FILE_REFRESH")


class VIEW3D_PT_kinect_coach(_KinectPanel, bpy.types.Panel):
    """Coach mode: a trainer demonstrates an exercise, one performer follows and is scored per repetition"""

    bl_idname = "VIEW3D_PT_kinect_coach"
    bl_label = "Coach"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        settings = kinect_settings(context.scene)
        session = live.active_session()
        col = layout.column()
        col.enabled = session is None  # taken when capture starts
        col.prop(settings, "use_coach")
        col.prop(settings, "coach_reference")
        col.prop(settings, "coach_slot")
        col.prop(settings, "coach_seated")
        row = col.row(align=True)
        row.prop(settings, "coach_trainer")
        row.operator("kinect.coach_make_trainer", text="", icon="ACTION")
        coach = coach_of(session)
        if coach is not None:
            box = layout.box()
            for line in coach.status_lines():
                box.label(text=line)
            for part, degrees in coach.worst_parts():
                box.label(text=f"{part}: {degrees:.0f}° off", icon="DOT")
            layout.operator("kinect.coach_report", icon="FILE_TEXT")
        row = layout.row()
        if settings.coach_last_session:
            row.label(text=bpy.path.basename(settings.coach_last_session.rstrip("/\\")), icon="FILE_FOLDER")
        row.operator("kinect.coach_delete_session", icon="TRASH")


classes = (KINECT_UL_action_map, VIEW3D_PT_kinect_actions, VIEW3D_PT_kinect_coach)


# Register in order, unregister in reverse (Blender's own helper).
register, unregister = bpy.utils.register_classes_factory(classes)
