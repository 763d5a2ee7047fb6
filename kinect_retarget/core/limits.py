"""Human range of motion per bone, measured on the rig, and the FK clamp (docs/DESIGN.md#ik).

Which local axis of a bone is "bending forward", and with which sign, depends
on how the rig's bones are rolled, so a fixed Euler table cannot say it. The
ranges are therefore given anatomically per *role* — what performer segment a
bone follows (thigh = hip → knee, shin = knee → ankle, forearm = elbow →
wrist, spine, neck) — and turned into per-axis limits on each rig from its
rest pose: the local axis (X or Z) whose positive rotation moves the bone's
tip toward the role's bending direction (knees toward the character's back;
thighs, elbows, spine and neck toward its front) is the flexion axis. Bones
without a role (clavicles, upper arms, hands, feet) take the preset's
``limits`` entry when it has one. The same table feeds Blender's per-bone IK
limits and clamps the FK result, so neither path bends a knee backwards.
Limits are ``(min, max)`` per local axis: X and Z bound the swing about
those axes, Y the twist about the bone (a swing–twist split, which, unlike
Euler angles, does not flip near large twists). Degrees throughout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .coords import wrap_deg
from .quat import quat_conjugate, quat_multiply


@dataclass(frozen=True)
class Role:
    """Anatomical range of one kind of joint: flexion toward ``bend`` ("front"/"back"), then the rest."""

    bend: str
    flexion: float
    extension: float
    side: float
    twist: float


# Ranges after the usual clinical tables (e.g. AAOS normal joint motion), widened to what a deep
# squat needs (hip ~135° with the pelvis tilted, knee ~155°): hip extension 30°, elbow 0–150° with
# ±90° forearm rotation, the trunk as one segment, neck flexion/extension 50°/60°.
ROLES = {
    "thigh": Role("front", 135.0, 30.0, 50.0, 45.0),
    "shin": Role("back", 155.0, 5.0, 10.0, 10.0),
    "forearm": Role("front", 150.0, 5.0, 10.0, 90.0),
    "spine": Role("front", 90.0, 30.0, 35.0, 45.0),  # the whole trunk: presets drive one spine bone
    "neck": Role("front", 50.0, 60.0, 45.0, 70.0),
}


def role_of(base: str, lead: str) -> str | None:
    """The role of a bone that follows the segment ``base → lead`` (canonical joint names)."""
    pairs = {
        ("Hip", "Knee"): "thigh", ("Knee", "Ankle"): "shin", ("Elbow", "Wrist"): "forearm",
        ("Elbow", "Hand"): "forearm",
    }
    for (a, b), role in pairs.items():
        if base.startswith(a) and lead.startswith(b):
            return role
    if base in ("SpineBase", "SpineMid") and lead in ("SpineMid", "SpineShoulder"):
        return "spine"
    if base in ("SpineShoulder", "Neck") and lead in ("Neck", "Head"):
        return "neck"
    return None


def _axis_and_sign(rest_rot: np.ndarray, toward: np.ndarray) -> tuple[int, float]:
    """The local axis (0 = X, 2 = Z) whose positive rotation moves the bone tip most along ``toward``."""
    y = rest_rot[:, 1] / np.linalg.norm(rest_rot[:, 1])
    moves = {k: float(np.dot(np.cross(rest_rot[:, k] / np.linalg.norm(rest_rot[:, k]), y), toward)) for k in (0, 2)}
    axis = max(moves, key=lambda k: abs(moves[k]))
    return axis, (1.0 if moves[axis] > 0 else -1.0)


def measured_limits(rig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{rig bone: (min (3,), max (3,))}`` for every mapped bone with a role (``rig``: a RetargetRig)."""
    rest = rig.rest
    back = rig.world_to_armature @ rig.facing[:, 1]
    back /= max(np.linalg.norm(back), 1e-12)
    out = {}
    root = rig.bone_map.get(rig.preset.root_bone, rig.preset.root_bone) if rig.preset.root_bone else None
    for entry, bone_index in zip(rig.entries, rig.mapped):
        if rig.preset.kind != "humanoid":
            break
        if rest.bone_names[bone_index] == root:
            continue  # the root's rotation is the whole body's orientation: never limited
        role_name = role_of(entry.base[0], entry.lead[0])
        if role_name is None:
            continue
        role = ROLES[role_name]
        toward = back if role.bend == "back" else -back
        axis, sign = _axis_and_sign(rest.rest_matrices[bone_index][:3, :3], toward)
        side_axis = 2 - axis
        lo, hi = np.zeros(3), np.zeros(3)
        lo[1], hi[1] = -role.twist, role.twist
        lo[side_axis], hi[side_axis] = -role.side, role.side
        lo[axis], hi[axis] = (-role.extension, role.flexion) if sign > 0 else (-role.flexion, role.extension)
        out[rest.bone_names[bone_index]] = (lo, hi)
    return out


def limit_table(rig) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Range of motion of every limited rig bone: measured roles, else the preset's entry."""
    table = {}
    for name, lim in rig.preset.limits.items():
        if isinstance(lim, dict) and "min" in lim and "max" in lim:
            table[rig.bone_map.get(name, name)] = (np.asarray(lim["min"], float), np.asarray(lim["max"], float))
    table.update(measured_limits(rig))
    return table


def swing_twist(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split rotations ``(N, 4)`` w-x-y-z into (swing rotation vector about X/Z (N, 3) degrees, twist about Y (N,) degrees).

    ``q = swing · twist`` with the twist about the bone's own axis (local Y); unlike Euler angles this
    has no flip near ±90° of twist, so each part can be clamped on its own.
    """
    q = np.asarray(q, dtype=np.float64)
    w, y = q[:, 0], q[:, 2]
    norm = np.hypot(w, y)
    safe = norm > 1e-9
    tw = np.zeros_like(q)
    tw[:, 0] = np.where(safe, w / np.where(safe, norm, 1.0), 1.0)
    tw[:, 2] = np.where(safe, y / np.where(safe, norm, 1.0), 0.0)
    twist = np.degrees(2.0 * np.arctan2(tw[:, 2], tw[:, 0]))
    twist = wrap_deg(twist)
    swing = quat_multiply(q, quat_conjugate(tw))
    swing *= np.where(swing[:, :1] < 0, -1.0, 1.0)
    angle = 2.0 * np.arctan2(np.linalg.norm(swing[:, 1:], axis=1), swing[:, 0])
    axis = swing[:, 1:] / np.maximum(np.linalg.norm(swing[:, 1:], axis=1, keepdims=True), 1e-12)
    return np.degrees(axis * angle[:, None]), twist


def _from_swing_twist(swing_deg: np.ndarray, twist_deg: np.ndarray) -> np.ndarray:
    angle = np.radians(np.linalg.norm(swing_deg, axis=1))
    axis = swing_deg / np.maximum(np.linalg.norm(swing_deg, axis=1, keepdims=True), 1e-12)
    sw = np.c_[np.cos(angle / 2), axis * np.sin(angle / 2)[:, None]]
    t = np.radians(twist_deg) / 2
    tw = np.stack([np.cos(t), np.zeros_like(t), np.sin(t), np.zeros_like(t)], axis=1)
    return quat_multiply(sw, tw)


def clamp_rotations(quats: np.ndarray, bone_names, table) -> np.ndarray:
    """Local rotations ``(..., B, 4)`` w-x-y-z clamped to each limited bone's range.

    The range's X and Z bound the swing about those axes, Y bounds the twist.
    """
    q = np.array(quats, dtype=np.float64, copy=True)
    limited = [(b, table[name]) for b, name in enumerate(bone_names) if table.get(name) is not None]
    if not limited or q.size == 0:
        return q
    # Every limited bone of every frame in one stack (rows are independent: the same numbers as bone by bone).
    cols = np.array([b for b, _ in limited], dtype=np.intp)
    flat = np.moveaxis(q[..., cols, :], -2, 0).reshape(-1, 4)  # (bones · frames, 4), bone-major
    per_row = flat.shape[0] // len(limited)
    lo = np.repeat(np.array([lim[0] for _, lim in limited], dtype=np.float64), per_row, axis=0)
    hi = np.repeat(np.array([lim[1] for _, lim in limited], dtype=np.float64), per_row, axis=0)
    swing, twist = swing_twist(flat)
    cs = swing.copy()
    cs[:, 0] = np.clip(swing[:, 0], lo[:, 0], hi[:, 0])
    cs[:, 2] = np.clip(swing[:, 2], lo[:, 2], hi[:, 2])
    ct = np.clip(twist, lo[:, 1], hi[:, 1])
    changed = (np.abs(cs - swing).max(axis=1) > 1e-9) | (np.abs(ct - twist) > 1e-9)
    if changed.any():
        new = _from_swing_twist(cs[changed], ct[changed])
        # Keep each quaternion in the hemisphere it came from (no q/−q flips between frames).
        new *= np.where((new * flat[changed]).sum(axis=1) < 0, -1.0, 1.0)[:, None]
        flat[changed] = new
        q[..., cols, :] = np.moveaxis(flat.reshape(len(limited), *q.shape[:-2], 4), 0, -2)
    return q


def violations(quats: np.ndarray, bone_names, table, *, tolerance_deg: float = 1.0) -> dict[str, float]:
    """Worst excursion beyond its range (degrees) of every bone that leaves it, over ``quats (..., B, 4)``."""
    out = {}
    for b, name in enumerate(bone_names):
        lim = table.get(name)
        if lim is None:
            continue
        swing, twist = swing_twist(np.asarray(quats)[..., b, :].reshape(-1, 4))
        values = np.c_[swing[:, 0], twist, swing[:, 2]]
        over = np.maximum(values - lim[1], lim[0] - values).max()
        if over > tolerance_deg:
            out[name] = float(over)
    return out
