"""The capture set-up of a Rigify generated rig: the switches that make its deform bones follow the FK controls.

A generated Rigify rig (``rigify_generate``: object "rig", ~700 bones) keeps
its mode switches as custom properties on a few pose bones, read by drivers:

* ``IK_FK`` on ``upper_arm_parent.L/R`` and ``thigh_parent.L/R``: 0 = the
  ORG/DEF limb follows the IK controls, 1 = the FK controls (which the
  ``rigify`` preset drives). In IK mode the skin ignores the capture.
* ``FK_limb_follow`` on the same bones: the influence of a COPY_ROTATION from
  ``root`` on the FK limb's parent; 0 lets the limb follow its shoulder/hip.
* ``neck_follow`` / ``head_follow`` on ``torso``: the neck and head keep
  ``1 − follow`` of the torso's rotation (COPY_ROTATION on ``MCH-ROT-neck`` /
  ``MCH-ROT-head``) instead of following their parents; at 1 they follow
  the chest and the neck as the captured spine does.

``apply_capture_setup`` switches them and remembers the previous values on
the armature object (``KR_RIGIFY_STATE``, a JSON string, so it survives
save and reload); ``remove_capture_setup`` puts them back. What remains
constraint-driven (the chest half-following ``MCH-spine.003``, the arm
hanging off ``ORG-shoulder``) is corrected by ``pose.EvaluatedCorrection``,
which works on any rig.
"""

from __future__ import annotations

import json

import bpy

STATE_KEY = "KR_RIGIFY_STATE"
CAPTURE_SWITCHES = {"IK_FK": 1.0, "FK_limb_follow": 0.0, "neck_follow": 1.0, "head_follow": 1.0}
"""Custom property → the value capture needs (Rigify 0.6+ names, bpy 4.5 and 5.0)."""


def capture_switches(obj: bpy.types.Object) -> list[tuple[str, str, float]]:
    """``[(pose bone, property, current value)]`` of every capture switch ``obj`` carries (empty: not Rigify)."""
    if obj is None or obj.type != "ARMATURE":
        return []
    out = []
    for pb in obj.pose.bones:
        for key in CAPTURE_SWITCHES:
            if key in pb.keys():
                value = pb[key]
                if isinstance(value, (int, float)):
                    out.append((pb.name, key, float(value)))
    return out


def is_rigify_rig(obj: bpy.types.Object) -> bool:
    """Whether ``obj`` is a generated Rigify rig with switches this module knows."""
    return bool(capture_switches(obj))


def has_capture_setup(obj: bpy.types.Object) -> bool:
    return bool(obj is not None and obj.get(STATE_KEY))


def _set(pb: bpy.types.PoseBone, key: str, value: float) -> None:
    """Set a switch keeping the property's type (Rigify makes some of them ints)."""
    pb[key] = type(pb[key])(value) if isinstance(pb[key], int) and float(value).is_integer() else float(value)


def apply_capture_setup(obj: bpy.types.Object) -> list[str]:
    """Switch ``obj``'s Rigify controls for capture (limbs FK, neck and head follow their parents).

    Returns one line per change for the status/panel (``"upper_arm_parent.L IK_FK 0 → 1"``); empty when
    ``obj`` is not a Rigify rig or is already set up. The first values seen are the ones
    ``remove_capture_setup`` restores, also when this is called again (another slot, another bake).
    Evaluates the view layer so constraint influences driven by the switches are current.
    """
    switches = capture_switches(obj)
    if not switches:
        return []
    state = json.loads(obj[STATE_KEY]) if obj.get(STATE_KEY) else {"props": []}
    remembered = {(b, k) for b, k, _ in state["props"]}
    changed = []
    for bone, key, value in switches:
        want = CAPTURE_SWITCHES[key]
        if abs(value - want) < 1e-9:
            continue
        if (bone, key) not in remembered:
            state["props"].append([bone, key, value])
        _set(obj.pose.bones[bone], key, want)
        changed.append(f"{bone} {key} {value:g} → {want:g}")
    obj[STATE_KEY] = json.dumps(state)
    obj.update_tag()
    bpy.context.view_layer.update()
    return changed


def remove_capture_setup(obj: bpy.types.Object) -> bool:
    """Put back the switches ``apply_capture_setup`` changed on ``obj``; False if it had no capture set-up."""
    raw = obj.get(STATE_KEY) if obj is not None else None
    if not raw:
        return False
    for bone, key, value in json.loads(raw).get("props", []):
        pb = obj.pose.bones.get(bone)
        if pb is not None and key in pb.keys():
            _set(pb, key, value)
    del obj[STATE_KEY]
    obj.update_tag()
    bpy.context.view_layer.update()
    return True


def setup_summary(changes: list[str]) -> str:
    """One status line for what ``apply_capture_setup`` switched."""
    if not changes:
        return ""
    limbs = sum(1 for c in changes if " IK_FK " in c)
    parts = [f"{limbs} limb(s) to FK"] if limbs else []
    if any("_follow " in c and "FK_limb" not in c for c in changes):
        parts.append("neck/head follow their parents")
    if any("FK_limb_follow" in c for c in changes):
        parts.append("FK limbs follow their shoulders/hips")
    return "Rigify capture set-up: " + ", ".join(parts)


__all__ = ["STATE_KEY", "CAPTURE_SWITCHES", "capture_switches", "is_rigify_rig", "has_capture_setup",
           "apply_capture_setup", "remove_capture_setup", "setup_summary"]
