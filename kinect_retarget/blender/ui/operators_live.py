"""Operators of action-driven rigs and coach mode: map labels, teach and retrain, make the trainer, report.

Thin shells like ``operators``: read the sidebar's settings, call one
function of ``actions_live``, ``live_extras`` or ``coach_live``, report.
"""

from __future__ import annotations

from pathlib import Path

import bpy
from bpy.props import StringProperty

from ... import coach_report
from ...errors import KinectRetargetError
from ..actions.teach import TEACH_MANIFEST, train_model
from ..capture import extensions
from ..capture import session as live
from ..coach.live import latest_session
from ..coach.trainer import make_trainer
from . import prefs
from .operators import _report_error
from .settings import active_index, active_slot, kinect_settings

COACH_FOLDER = "coach"


def _active_slot(context):
    return active_slot(kinect_settings(context.scene))


# ---------------------------------------------------------------- action map


class KINECT_OT_action_map_add(bpy.types.Operator):
    """Map another action label of the active performer to one of its rig's Actions"""

    bl_idname = "kinect.action_map_add"
    bl_label = "Add Action Mapping"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and _active_slot(context) is not None

    def execute(self, context):
        slot = _active_slot(context)
        slot.action_map.add()
        slot.active_action_map = len(slot.action_map) - 1
        return {"FINISHED"}


class KINECT_OT_action_map_remove(bpy.types.Operator):
    """Remove the selected action mapping of the active performer"""

    bl_idname = "kinect.action_map_remove"
    bl_label = "Remove Action Mapping"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        slot = _active_slot(context) if context.scene is not None else None
        return slot is not None and len(slot.action_map) > 0 and live.active_session() is None

    def execute(self, context):
        slot = _active_slot(context)
        slot.action_map.remove(slot.active_action_map)
        slot.active_action_map = max(0, min(slot.active_action_map, len(slot.action_map) - 1))
        return {"FINISHED"}


# ---------------------------------------------------------------- teaching


class KINECT_OT_teach_record(bpy.types.Operator):
    """Record the live performers for a few seconds under the label: a labelled take for retraining"""

    bl_idname = "kinect.teach_record"
    bl_label = "Record Action"

    @classmethod
    def poll(cls, context):
        session = live.active_session()
        return session is not None and extensions.teaching(session) is None and not session.recording

    def execute(self, context):
        settings = kinect_settings(context.scene)
        try:
            take = extensions.start_teaching(live.active_session(), settings.teach_label, settings.teach_seconds)
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"recording {settings.teach_label!r} for {settings.teach_seconds:.0f} s to {take.name}")
        return {"FINISHED"}


class KINECT_OT_teach_train(bpy.types.Operator):
    """Retrain the action model from your labelled recordings and use it for the active performer"""

    bl_idname = "kinect.teach_train"
    bl_label = "Retrain"

    def execute(self, context):
        settings = kinect_settings(context.scene)
        slot = _active_slot(context)
        try:
            folder = extensions.teach_folder(prefs.take_folder(context))
            manifest = folder / TEACH_MANIFEST
            if not manifest.is_file():
                self.report({"ERROR"}, f"nothing taught yet ({manifest} is missing): record an action first")
                return {"CANCELLED"}
            out = folder / "model.npz"
            model = train_model(manifest, out, include_bundled=settings.teach_include_bundled)
            if slot is not None:
                slot.action_model = str(out)
                session = live.active_session()
                if session is not None:
                    extensions.reload_model(session, active_index(settings.slots, settings.active_slot), str(out))
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"model with {len(model.classes)} actions saved to {out}")
        return {"FINISHED"}


# ---------------------------------------------------------------- coach


class KINECT_OT_coach_make_trainer(bpy.types.Operator):
    """Bake the exercise's source motion onto the trainer armature so it can demonstrate it"""

    bl_idname = "kinect.coach_make_trainer"
    bl_label = "Make Trainer"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.scene is not None and kinect_settings(context.scene).coach_trainer is not None \
            and live.active_session() is None

    def execute(self, context):
        settings = kinect_settings(context.scene)
        try:
            action = make_trainer(context.scene, settings.coach_trainer, settings.coach_reference)
        except KinectRetargetError as e:
            return _report_error(self, e)
        self.report({"INFO"}, f"{settings.coach_trainer.name} demonstrates {action.name}")
        return {"FINISHED"}


class KINECT_OT_coach_report(bpy.types.Operator):
    """Save this coach session's report (summary.json, repetitions.csv, report.html) on this computer"""

    bl_idname = "kinect.coach_report"
    bl_label = "Save Report"

    @classmethod
    def poll(cls, context):
        session = live.active_session()
        return session is not None and extensions.coach_of(session) is not None

    def execute(self, context):
        session = live.active_session()
        try:
            out = extensions.coach_of(session).save_report(prefs.take_folder(context) / COACH_FOLDER, take=session.take_path)
        except KinectRetargetError as e:
            return _report_error(self, e)
        kinect_settings(context.scene).coach_last_session = str(out)
        self.report({"INFO"}, f"report saved: {out / 'report.html'}")
        return {"FINISHED"}


class KINECT_OT_coach_delete_session(bpy.types.Operator):
    """Delete a saved coach session (its report, scores and take copy) for good"""

    bl_idname = "kinect.coach_delete_session"
    bl_label = "Delete Session"

    filepath: StringProperty(name="Session", subtype="DIR_PATH",
                             description="Session folder to delete; empty = the last one saved")

    def invoke(self, context, event):
        return context.window_manager.invoke_confirm(self, event)

    def execute(self, context):
        settings = kinect_settings(context.scene)
        path = self.filepath or settings.coach_last_session
        if not path:
            latest = latest_session(prefs.take_folder(context) / COACH_FOLDER)
            path = str(latest) if latest is not None else ""
        if not path:
            self.report({"ERROR"}, "no coach session saved yet; nothing deleted")
            return {"CANCELLED"}
        try:
            coach_report.delete_session(Path(bpy.path.abspath(path)))
        except KinectRetargetError as e:
            return _report_error(self, e)
        if settings.coach_last_session == path:
            settings.coach_last_session = ""
        self.report({"INFO"}, f"deleted {path}")
        return {"FINISHED"}


classes = (KINECT_OT_action_map_add, KINECT_OT_action_map_remove, KINECT_OT_teach_record, KINECT_OT_teach_train,
           KINECT_OT_coach_make_trainer, KINECT_OT_coach_report, KINECT_OT_coach_delete_session)


# Register in order, unregister in reverse (Blender's own helper).
register, unregister = bpy.utils.register_classes_factory(classes)
