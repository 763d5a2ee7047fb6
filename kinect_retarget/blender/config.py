"""Plain values the Blender layer passes around: how a slot is driven, an action binding, coach mode, a bake.

Nothing here reads the scene or does work: ``ui.settings`` copies the sidebar
into these when capture starts or a bake runs, and every floor below the UI
takes them as arguments (docs/ARCHITECTURE.md#floors).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.ik import SEGMENTS

CALIBRATION_KEYS = ("shoulder_width", "hip_width", "performer_hip_height", "turn_low", "turn_high") + tuple(SEGMENTS)
"""What Calibrate stores on a slot (``ui.props.KinectSlot``), metres; 0 there = not calibrated."""


@dataclass(frozen=True)
class ActionBinding:
    """One label → Action of the rig; ``blend_in``/``blend_out`` in seconds, ``loop`` while the label lasts."""

    label: str
    action: str
    loop: bool = True
    blend_in: float = 0.3
    blend_out: float = 0.3


@dataclass
class SlotConfig:
    """How one performer slot is driven: a copy of the sidebar's ``KinectSlot`` taken when capture starts."""

    armature: str
    preset: str = "auto"
    mirror: bool = False
    use_smoothing: bool = True
    smoothing: str = "one_euro"
    smoothing_strength: float = 0.5
    use_turning: bool = True
    torso_drive: str = "chest"  # core.pipeline.TORSO_DRIVES: which filtered region drives the upper body
    face_drive: bool = True  # core.pipeline.PipelineSettings.face_drive: a source's face yaw turns the neck and head
    use_root: bool = True
    root_scale: float = 0.0
    lock_horizontal: bool = False
    use_ik: bool = True
    ik_arms: bool = True
    ik_legs: bool = True
    ik_spine: bool = False
    ik_influence: float = 1.0
    ik_calibrated_reach: bool = False
    show_overlay: bool = False
    calibration: dict = field(default_factory=dict)
    mode: str = "pose"  # "pose": joint-by-joint mapping; "actions": recognised actions play the rig's Actions
    action_model: str = ""  # .npz of `classify train`; empty = the bundled model
    idle_action: str = ""  # Action played while no action is recognised; empty = rest
    actions: tuple = ()  # ActionBinding per mapped label


@dataclass(frozen=True)
class CoachConfig:
    """Coach mode settings taken when capture starts: which slot, which exercise, the trainer rig."""

    slot: int = 0
    reference: str = "squat"
    seated: bool = False
    trainer: str = ""  # armature name, empty = no trainer shown


@dataclass
class BakeOptions:
    """``latency_offset_s`` seconds added to take time; ``tolerance_deg`` for key reduction (None = off)."""

    latency_offset_s: float = 0.0
    push_nla: bool = False
    tolerance_deg: float | None = None
    mode: str = "fk"
    trim_start: float = 0.0
    trim_end: float = 0.0


__all__ = ["CALIBRATION_KEYS", "ActionBinding", "SlotConfig", "CoachConfig", "BakeOptions"]
