"""Scene properties of the Kinect sidebar: the source, the performer slots, recording, baking and takes.

Everything the user sets lives here (``scene.kinect``), so it is saved with the
.blend file; the live state (the running capture, its statistics) lives in
``capture.session`` and is never saved. Declarations only: what the values
mean in work is ``ui.settings``'s, which every update callback here calls.
"""

from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from ... import coach_report
from ...core.presets import bundled_names
from ...core.slots import DEFAULT_RELEASE_AFTER, MAX_SLOTS
from ...errors import KinectRetargetError
from ..actions.model import bundled_labels
from . import overlay, settings

SOURCES = (
    ("replay", "Replay Take", "Play a recorded take (.krec, NTU, CSV, KERAAL, BVH) as if it were live"),
    ("kinect2", "Kinect v2", "Kinect for Windows v2 / Xbox One Kinect through the Kinect SDK 2.0 (Windows)"),
    ("azure", "Azure Kinect", "Azure Kinect or Orbbec Femto through the k4a and k4abt SDKs"),
    ("kinect1", "Kinect v1", "Kinect for Xbox 360 (motor and LED over USB; skeleton needs the SDK 1.8)"),
    ("osc", "OSC (NI mate, OSCeleton…)", "Joints sent over OSC by NI mate, OSCeleton, a Kinect SDK bridge, "
     "KinectV2-OSC or Nuitrack; the sender is recognised and named below"),
    ("tcp", "Network bridge", "A reader on another machine started with --serve HOST:PORT --token T"),
)

SMOOTHING = (
    ("holt", "Holt (Kinect SDK)", "The Kinect SDK's double-exponential filter on joint positions"),
    ("one_euro", "One Euro", "Speed-adaptive low-pass: smooth when still, responsive when moving"),
    ("none", "None", "Raw joints, no smoothing"),
)

TORSO_DRIVES = (
    ("chest", "Chest", "The pelvis turns by the filtered pelvis yaw; the filtered chest yaw places the shoulders "
                       "and the spine shares the twist (the Kinect's shoulder depth does not reach the arms)"),
    ("pelvis", "Pelvis Only", "The pelvis yaw turns the whole body; the chest twists as the Kinect shoulders say"),
)

BAKE_MODES = (
    ("fk", "FK keys", "Rotation and root keys for every mapped bone, from the retargeted pose"),
    ("visual", "Visual (IK applied)", "Plain FK keys of the pose as evaluated with the IK constraints (for export)"),
    ("keep_ik", "Keep IK", "FK keys plus keys on the IK targets, constraints kept"),
)


def _is_armature(_self, obj) -> bool:
    return obj is not None and obj.type == "ARMATURE"


def _preset_search(_self, _context, edit_text):
    """Preset names for the search field: 'auto' and every preset the add-on knows."""
    return [n for n in ["auto", *bundled_names()] if edit_text.lower() in n.lower()]


SLOT_MODES = (
    ("pose", "Pose", "Map the performer's joints onto the rig's bones (humanoids, and non-humanoids through a preset)"),
    ("actions", "Actions", "Recognise the performer's action and play the rig's Action mapped to it (NLA cross-fade)"),
)


def _label_search(self, context, edit_text):
    """Labels of the bundled action model for the search field (a retrained model may know more)."""
    return [n for n in bundled_labels() if edit_text.lower() in n.lower()]


def _reference_search(_self, _context, edit_text):
    """The bundled coach exercises for the search field (a reference .npz or take path is accepted too)."""
    return [n for n in coach_report.bundled_references() if edit_text.lower() in n.lower()]


def _overlay_changed(_self, context):
    overlay.sync(context.scene)


class KinectActionMap(bpy.types.PropertyGroup):
    """One recognised action label and the Action of this rig it plays"""

    label: StringProperty(name="Label", default="", search=_label_search,
                          description="Action label the classifier reports (for example wave_hand or squat)")
    action: PointerProperty(name="Action", type=bpy.types.Action,
                            description="The rig's Action played while this label is recognised")
    loop: BoolProperty(name="Loop", default=True, description="Loop the Action for as long as the label lasts")
    blend_in: FloatProperty(name="Blend In", default=0.3, min=0.0, soft_max=2.0, unit="TIME_ABSOLUTE",
                            description="Seconds the Action takes to fade in when its label is recognised")
    blend_out: FloatProperty(name="Blend Out", default=0.3, min=0.0, soft_max=2.0, unit="TIME_ABSOLUTE",
                             description="Seconds the Action takes to fade out when its label ends")


def _calibrated_length(name: str, what: str) -> dict:
    """Keyword arguments of one T-pose limb-length property."""
    return {"name": name, "default": 0.0, "min": 0.0, "unit": "LENGTH",
            "description": f"Calibrated length of this performer's {what} (T-pose); 0 = not calibrated"}


class KinectSlot(bpy.types.PropertyGroup):
    """One performer slot: which armature a tracked body drives, and how."""

    armature: PointerProperty(name="Armature", type=bpy.types.Object, poll=_is_armature,
                              description="The armature this performer drives")
    preset: StringProperty(name="Preset", default="auto", search=_preset_search,
                           description="Bone map for this rig; 'auto' picks the preset that matches best")
    mirror: BoolProperty(name="Mirror", default=False,
                         description="Swap left and right so the character moves like a mirror image")
    use_smoothing: BoolProperty(name="Smoothing", default=True, description="Smooth the joints' jitter")
    smoothing: EnumProperty(name="Filter", items=SMOOTHING, default="one_euro", description="Jitter filter")
    smoothing_strength: FloatProperty(name="Strength", default=0.5, min=0.0, max=1.0, subtype="FACTOR",
                                      description="0 = raw joints, 1 = heaviest smoothing")
    use_turning: BoolProperty(name="Turning Filter", default=True,
                              description="Estimate the facing from shoulder and hip widths so side-on and "
                                          "back-facing poses do not flip")
    torso_drive: EnumProperty(name="Torso", items=TORSO_DRIVES, default="chest",
                              description="Which filtered region drives the upper body (needs the turning filter)")
    face_drive: BoolProperty(name="Face Turns Head", default=True,
                             description="When the sensor gives a face yaw (Azure Kinect, Orbbec Femto), the neck "
                                         "and head turn by it relative to the chest; other sensors: no effect")
    use_root: BoolProperty(name="Root Motion", default=True,
                           description="Move the Hips with the performer's pelvis, scaled by σ")
    root_scale: FloatProperty(name="σ", default=0.0, min=0.0, soft_max=5.0,
                              description="Character hip height / performer hip height; 0 = calibrate automatically")
    lock_horizontal: BoolProperty(name="In Place", default=False,
                                  description="Keep the root in place horizontally (height still follows)")
    use_ik: BoolProperty(name="IK", default=True,
                         description="Refine the pose with IK on the five chains (feet stay on the floor)")
    ik_arms: BoolProperty(name="Arms", default=True, description="IK on both arms")
    ik_legs: BoolProperty(name="Legs", default=True, description="IK on both legs, with foot locking")
    ik_spine: BoolProperty(name="Spine", default=False, description="IK on the waist/spine chain")
    ik_influence: FloatProperty(name="Influence", default=1.0, min=0.0, max=1.0, subtype="FACTOR",
                                description="How strongly the IK chains pull the pose")
    show_overlay: BoolProperty(name="Overlay", default=False, update=_overlay_changed,
                               description="Draw this performer's raw skeleton in the viewport, "
                                           "joints coloured by tracking state")
    mode: EnumProperty(name="Drive", items=SLOT_MODES, default="pose",
                       description="Pose the rig joint by joint, or play its Actions for recognised actions")
    action_model: StringProperty(name="Action Model", subtype="FILE_PATH",
                                 options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                 description="Action classifier (.npz from 'classify train' or Retrain); "
                                             "empty = the bundled model")
    idle_action: PointerProperty(name="Idle Action", type=bpy.types.Action,
                                 description="Action played while no action is recognised; empty = rest pose")
    action_map: CollectionProperty(type=KinectActionMap, name="Action Map")
    active_action_map: IntProperty(name="Active Mapping", default=0, min=0)
    # Calibration results (T-pose), 0 = not calibrated yet.
    shoulder_width: FloatProperty(name="Shoulder Width", default=0.0, min=0.0, unit="LENGTH",
                                  description="Calibrated frontal shoulder width of this performer")
    hip_width: FloatProperty(name="Hip Width", default=0.0, min=0.0, unit="LENGTH",
                             description="Calibrated frontal hip width of this performer")
    performer_hip_height: FloatProperty(name="Hip Height", default=0.0, min=0.0, unit="LENGTH",
                                        description="Calibrated pelvis height of this performer")
    turn_low: FloatProperty(name="Turn Low", default=0.0, min=0.0, unit="LENGTH",
                            description="Shoulder width below which the performer counts as side-on")
    turn_high: FloatProperty(name="Turn High", default=0.0, min=0.0, unit="LENGTH",
                             description="Shoulder width above which the performer counts as facing")
    # Limb lengths from the T-pose (median over its tracked frames), metres; 0 = not calibrated.
    upper_arm_l: FloatProperty(**_calibrated_length("Upper Arm L", "shoulder to elbow, left"))
    forearm_l: FloatProperty(**_calibrated_length("Forearm L", "elbow to wrist, left"))
    upper_arm_r: FloatProperty(**_calibrated_length("Upper Arm R", "shoulder to elbow, right"))
    forearm_r: FloatProperty(**_calibrated_length("Forearm R", "elbow to wrist, right"))
    thigh_l: FloatProperty(**_calibrated_length("Thigh L", "hip to knee, left"))
    shin_l: FloatProperty(**_calibrated_length("Shin L", "knee to ankle, left"))
    thigh_r: FloatProperty(**_calibrated_length("Thigh R", "hip to knee, right"))
    shin_r: FloatProperty(**_calibrated_length("Shin R", "knee to ankle, right"))
    spine_length: FloatProperty(**_calibrated_length("Spine", "pelvis to the base of the neck"))
    ik_calibrated_reach: BoolProperty(
        name="Reach from Calibration", default=False,
        description="Measure the IK reach against the T-pose limb lengths instead of each frame's measured "
                    "segments (off by default: on simulated Kinect data the measured segments follow the "
                    "true reach better, since they shrink with a foreshortened limb)")


class KinectTake(bpy.types.PropertyGroup):
    """A recorded take on disk, as the take browser lists it."""

    filepath: StringProperty(name="File", subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                             description="The .krec file of this take")
    frames: IntProperty(name="Frames", default=0, min=0, description="Frames in the take")
    duration: FloatProperty(name="Duration", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
                            description="Length of the take in seconds")
    bodies: IntProperty(name="Bodies", default=0, min=0, description="Tracked bodies seen in the take")
    trim_start: FloatProperty(name="Trim Start", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
                              description="Seconds cut from the start when baking or scrubbing")
    trim_end: FloatProperty(name="Trim End", default=0.0, min=0.0, unit="TIME_ABSOLUTE",
                            description="Seconds cut from the end when baking or scrubbing")


def _scrub_changed(self, context):
    try:
        settings.scrub_active_take(context.scene, self.scrub_time)
    except KinectRetargetError as e:  # an update callback cannot report: say it on the console, once per change
        print(f"Kinect Retarget: cannot scrub the take: {e}")


class KinectSettings(bpy.types.PropertyGroup):
    """Everything the Kinect sidebar sets, stored on the scene."""

    source: EnumProperty(name="Source", items=SOURCES, default="replay", description="Where the bodies come from")
    replay_path: StringProperty(name="Take", subtype="FILE_PATH", options={"PATH_SUPPORTS_BLEND_RELATIVE"},
                                description="Take file to replay (.krec or any format the add-on converts)")
    replay_speed: FloatProperty(name="Speed", default=1.0, min=0.05, max=8.0, description="Replay speed factor")
    replay_loop: BoolProperty(name="Loop", default=True, description="Start the take over when it ends")
    network_address: StringProperty(name="Address", default="127.0.0.1:7300",
                                    description="HOST:PORT of the reader started with --serve on the sensor machine")
    # The bridge token is an add-on preference (prefs.network_token): a scene property would be saved in every .blend.
    release_after: FloatProperty(name="Release After", default=DEFAULT_RELEASE_AFTER, min=0.0, max=30.0,
                                 unit="TIME_ABSOLUTE",
                                 description="Seconds a lost body holds its slot before a newcomer may take it")

    slots: CollectionProperty(type=KinectSlot, name="Performers")
    active_slot: IntProperty(name="Active Performer", default=0, min=0)

    latency_offset_ms: FloatProperty(name="Latency Offset", default=0.0, soft_min=-500.0, soft_max=500.0,
                                     description="Milliseconds added to every take timestamp when baking "
                                                 "(moves keys later; negative moves them earlier)")
    bake_mode: EnumProperty(name="Bake", items=BAKE_MODES, default="fk", description="What the bake writes")
    bake_push_nla: BoolProperty(name="Push to NLA", default=False,
                                description="Put each baked Action on an NLA strip of track 'Kinect'")
    bake_reduce: BoolProperty(name="Reduce Keys", default=False,
                              description="Drop keys that linear interpolation reproduces within the tolerance")
    bake_tolerance_deg: FloatProperty(name="Tolerance", default=0.05, min=0.0, soft_max=2.0,
                                      description="Largest error (degrees of rotation, or mm of root motion) "
                                                  "that key reduction may introduce")
    use_gesture: BoolProperty(name="Hands-free", default=False,
                              description="Start/stop recording by holding a lasso hand (two fingers) for a second")
    countdown: IntProperty(name="Countdown", default=3, min=0, max=30,
                           description="Seconds between pressing Record and the take starting")

    use_coach: BoolProperty(name="Coach Mode", default=False,
                            description="Score one performer against a reference exercise while capturing")
    coach_reference: StringProperty(name="Exercise", default="squat", search=_reference_search,
                                    description="A bundled exercise, a reference .npz, or a take whose whole "
                                                "length is one repetition")
    coach_slot: IntProperty(name="Coached Performer", default=0, min=0, max=MAX_SLOTS - 1,
                            description="Performer slot (0 = the first) that coach mode follows")
    coach_trainer: PointerProperty(name="Trainer", type=bpy.types.Object, poll=_is_armature,
                                   description="Armature that demonstrates the exercise beside the performer")
    coach_seated: BoolProperty(name="Seated", default=False, description="A seated exercise: the legs are not scored")
    coach_last_session: StringProperty(name="Last Session", subtype="DIR_PATH",
                                       description="Folder of the coach report saved last")
    teach_label: StringProperty(name="Label", default="", search=_label_search,
                                description="Name of the action to teach (letters, digits, '_' or '-')")
    teach_seconds: FloatProperty(name="Seconds", default=6.0, min=2.0, max=60.0, unit="TIME_ABSOLUTE",
                                 description="How long to record the performer doing the action")
    teach_include_bundled: BoolProperty(name="With Bundled Samples", default=True,
                                        description="Retrain with the bundled labelled samples as well as "
                                                    "your own recordings")

    takes: CollectionProperty(type=KinectTake, name="Takes")
    active_take: IntProperty(name="Active Take", default=0, min=0)
    scrub_time: FloatProperty(name="Scrub", default=0.0, min=0.0, unit="TIME_ABSOLUTE", update=_scrub_changed,
                              description="Pose the rigs from the active take at this time, without baking")


classes = (KinectActionMap, KinectSlot, KinectTake, KinectSettings)


def register():
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.kinect = PointerProperty(type=KinectSettings, name="Kinect Retarget")


def unregister():
    if hasattr(bpy.types.Scene, "kinect"):
        del bpy.types.Scene.kinect
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
