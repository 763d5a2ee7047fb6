"""Quaternion retargeting (docs/DESIGN.md#retargeting): captured segment directions → each mapped bone's local rotation.

numpy only. ``bind(rest, preset)`` resolves a preset onto one rig's rest data
once; ``retarget_frames`` then turns canonical bodies in Blender world
``(P, F, 25, 3)`` into ``rotation_quaternion`` values ``(P, F, B, 4)`` for
every bone of the rig (identity for bones the preset does not drive),
batched over performers, frames and bones; ``Retargeter`` is the same for a
live stream, one frame at a time, holding lost bones.

Method, per mapped bone in hierarchy order (all in armature space):

* rest direction ``d``: bone head → head of the bone carrying the lead joint;
* swing: the minimal arc (Eq. 5–8 corrected: ``c = d×t/|d×t|``, ``θ = atan2(|d×t|, d·t)``,
  parallel and antiparallel handled) from ``d`` as the parent's current
  rotation carries it to the captured direction ``t`` — recomputed from rest
  every frame, never accumulated;
* twist about ``t`` from the secondary direction (a line such as the hip
  line, or the hinge plane of a limb), faded out where it is undefined;
* local: ``pose.matrix = parent.matrix · parent_rest⁻¹ · rest · basis``
  gives ``basis = r⁻¹ · Q_parent⁻¹ · Q · r`` with ``Q`` the bone's rotation
  from rest (armature space) and ``r`` its rest orientation.

All bones of one level of the mapped hierarchy are solved in one set of
array operations (``RetargetRig.levels``); unmapped bones keep their rest
rotation and follow their parents.

Quaternions are w-x-y-z.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..errors import ConfigError, RigError
from .presets import MatchReport, Preset, auto_detect, load_preset, resolve
from .quat import (cross3, hemisphere_continuous, left_matrix, matrix_from_quat, quat_between, quat_conjugate,
                   quat_from_axis_angle, quat_from_matrix, quat_multiply, quat_rotate, right_matrix, rotate_about_z,
                   unit_and_norm, vector_norm)
from .rig import RestData
from .skeleton import J, NUM_JOINTS

MIN_SEGMENT = 1e-4
"""Segments shorter than this (metres) carry no direction: the bone is treated as missing."""
HINGE_FADE_DEG = (10.0, 20.0)
"""A hinge limb bent less than the first angle has no usable bend plane; full twist from the second."""
LINE_FADE = (0.2, 0.4)
"""A twist line whose part perpendicular to the bone is below the first fraction of its length is ignored."""
SPINE_TWIST_PROFILE = ((0.0, 0.0), (0.4, 0.2), (1.0, 1.0))
"""Share of the pelvis-to-chest twist reached at a height along the spine chain (0 = its base, 1 = its top):
the lumbar part (the lower 40 %) turns about a fifth of it, the thoracic part the rest (axial rotation
about 2° per lumbar and 3° per thoracic level, White & Panjabi, *Clinical Biomechanics of the Spine*;
docs/DESIGN.md#retargeting)."""
HEAD_TWIST_PROFILE = ((0.0, 0.0), (0.4, 0.45), (1.0, 1.0))
"""Share of the head twist (``retarget_frames(head_twist=…)``, the face yaw relative to the chest) reached at a
height along the neck–head chain (0 = the neck bone's head, 1 = the head bone's tail), spread the way
:data:`SPINE_TWIST_PROFILE` spreads the chest's: the lower cervical spine (C2–C7) turns a little under half,
the atlanto-axial joint under the head (C1–C2) the rest (White & Panjabi; docs/DESIGN.md#torso-drive)."""
HEAD_LEADS = ("Neck", "Head")
"""The lead joints of the bones that make the neck–head chain (Mixamo ``Neck``/``Head``, Rigify ``neck``/``head``)."""

# ---------------------------------------------------------------- binding a preset to a rig


@dataclass
class RetargetRig:
    """A preset resolved onto one rig: everything the solver needs, as arrays.

    ``mapped (M,)`` rig bone indices in hierarchy order; ``rest_dir (M, 3)``
    and ``rest_secondary (M, 3)`` unit vectors in armature space;
    ``rest_quat (B, 4)`` every bone's rest orientation (armature space);
    ``facing (3, 3)`` the rig's facing frame in world (columns: its left,
    its back, up); ``world_to_armature (3, 3)`` for directions.
    ``head_chain (H,)`` the mapped bones (positions in ``mapped``) of the neck–head chain, bottom → top, and
    ``head_share (H,)`` the share of a head twist each reaches about its own axis (the last 1).
    """

    rest: RestData
    preset: Preset
    bone_map: dict[str, str]
    mapped: np.ndarray
    entries: list
    base_joints: list[tuple[int, ...]]
    lead_joints: list[tuple[int, ...]]
    lead_bones: list[int]
    mapped_parent: np.ndarray
    rest_quat: np.ndarray
    rest_dir: np.ndarray
    twist_kind: np.ndarray
    twist_joints: list[tuple[int, ...]]
    rest_secondary: np.ndarray
    transform: list
    facing: np.ndarray
    world_to_armature: np.ndarray
    warnings: list[str] = field(default_factory=list)
    sandwich: np.ndarray | None = None
    spine_chain: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    spine_share: np.ndarray = field(default_factory=lambda: np.zeros(0))
    spine_ends: tuple[int, int] = (-1, -1)
    head_chain: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    head_share: np.ndarray = field(default_factory=lambda: np.zeros(0))

    levels: list = field(default_factory=list)

    def __post_init__(self):
        r = self.rest_quat[self.mapped]
        self.sandwich = left_matrix(quat_conjugate(r)) @ right_matrix(r)  # (M, 4, 4): x ↦ r⁻¹ ⊗ x ⊗ r
        self.levels = _levels(self)

    @property
    def bone_names(self) -> list[str]:
        return self.rest.bone_names

    @property
    def mapped_names(self) -> list[str]:
        return [self.rest.bone_names[i] for i in self.mapped]

    @property
    def driven_names(self) -> list[str]:
        """The bones a pose writes: the mapped ones and the unmapped spine bones that share the chest twist."""
        mapped = set(self.mapped.tolist())
        return self.mapped_names + [self.rest.bone_names[b] for b in self.spine_chain if b not in mapped]

    def lead_bone_name(self, rig_bone: str) -> str | None:
        """The bone whose head stands for ``rig_bone``'s lead joint (None: its own tail)."""
        m = self.mapped_names.index(rig_bone)
        lb = self.lead_bones[m]
        return None if lb < 0 else self.rest.bone_names[lb]


@dataclass
class _Level:
    """Mapped bones whose mapped parents are all solved earlier, as arrays over the level's K bones."""

    index: np.ndarray          # (K,) positions in the mapped list
    parent_slot: np.ndarray    # (K,) mapped parent, or M (the identity slot) for roots
    base: np.ndarray           # (K, C) candidate joints, padded with the dummy joint 25
    lead: np.ndarray
    rest_dir: np.ndarray       # (K, 3)
    rest_secondary: np.ndarray
    twist_kind: np.ndarray     # (K,) 0 none, 1 line, 2 hinge
    twist_joints: np.ndarray   # (K, 3)
    sandwich: np.ndarray       # (K, 4, 4)
    transforms: list           # [(k, transform)] for non-humanoid entries
    twisted: bool
    head_share: np.ndarray     # (K,) share of the head twist each bone reaches (0 off the neck–head chain)
    headed: bool = field(init=False)             # a bone of the level reaches a share of the head twist

    def __post_init__(self):
        self.headed = bool(self.head_share.any())  # once per rig, not per frame


def _levels(rig: "RetargetRig") -> list[_Level]:
    M = len(rig.mapped)
    depth = np.zeros(M, dtype=np.intp)
    for m in range(M):
        p = rig.mapped_parent[m]
        depth[m] = 0 if p < 0 else depth[p] + 1

    def padded(lists):
        width = max(len(c) for c in lists)
        return np.array([list(c) + [NUM_JOINTS] * (width - len(c)) for c in lists], dtype=np.intp)

    out = []
    for d in range(int(depth.max()) + 1 if M else 0):
        idx = np.flatnonzero(depth == d)
        head = np.zeros(len(idx))
        for h, m in enumerate(rig.head_chain):
            head[idx == m] = rig.head_share[h]
        tj = np.array([list(rig.twist_joints[m]) + [rig.twist_joints[m][-1]] * (3 - len(rig.twist_joints[m]))
                       if rig.twist_joints[m] else [NUM_JOINTS] * 3 for m in idx], dtype=np.intp)
        out.append(_Level(
            index=idx, parent_slot=np.where(rig.mapped_parent[idx] < 0, M, rig.mapped_parent[idx]),
            base=padded([rig.base_joints[m] for m in idx]), lead=padded([rig.lead_joints[m] for m in idx]),
            rest_dir=rig.rest_dir[idx], rest_secondary=rig.rest_secondary[idx], twist_kind=rig.twist_kind[idx],
            twist_joints=tj, sandwich=rig.sandwich[idx],
            transforms=[(k, rig.transform[m]) for k, m in enumerate(idx) if rig.transform[m] is not None],
            twisted=bool(rig.twist_kind[idx].any()), head_share=head,
        ))
    return out


def _facing_frame(rest: RestData, preset: Preset, bone_map: Mapping[str, str]) -> np.ndarray:
    """Columns (left, back, up) of the rig in world, from its hip (else shoulder) line at rest."""
    heads = rest.world_heads()
    index = {n: i for i, n in enumerate(rest.bone_names)}
    for b in preset.bones:
        tw = b.twist
        lines = (("HipRight", "HipLeft"), ("ShoulderRight", "ShoulderLeft"))
        if tw is None or tw.kind != "line" or tw.joints not in lines:
            continue
        names = [bone_map.get(n) for n in tw.bones]
        if all(n in index for n in names):
            x = heads[index[names[1]]] - heads[index[names[0]]]
            x[2] = 0.0
            if np.linalg.norm(x) > 1e-9:
                x /= np.linalg.norm(x)
                z = np.array([0.0, 0.0, 1.0])
                return np.stack([x, np.cross(z, x), z], axis=1)
    return np.eye(3)


def _is_descendant(parents: np.ndarray, child: int, ancestor: int) -> bool:
    p = parents[child]
    while p >= 0:
        if p == ancestor:
            return True
        p = parents[p]
    return False


def _rest_direction(rest: RestData, e, b: int, bone_map, index, mapped_set, warnings) -> tuple[int, np.ndarray]:
    """``(lead bone index or −1, unit rest direction (3,))`` of mapped bone ``b`` in armature space."""
    name = rest.bone_names[b]
    heads = rest.heads
    lb = next((index[bone_map.get(n, n)] for n in e.lead_bone if bone_map.get(n, n) in index), -1)
    d = heads[lb] - heads[b] if lb >= 0 else rest.tails[b] - heads[b]
    if lb >= 0:
        if not _is_descendant(rest.parents, lb, b):
            warnings.append(f"{name}: lead bone {rest.bone_names[lb]!r} is not its descendant")
        else:
            p = rest.parents[lb]
            while p != b:
                if p in mapped_set:
                    warnings.append(f"{name}: mapped bone {rest.bone_names[p]!r} sits between it and its "
                                    f"lead bone {rest.bone_names[lb]!r}; its direction will drift")
                    break
                p = rest.parents[p]
    if np.linalg.norm(d) < 1e-9:
        lb = -1
        d = rest.tails[b] - heads[b]
    if np.linalg.norm(d) < 1e-9:
        raise RigError(f"bone {name!r} of {rest.name!r} has zero length and no lead bone; it cannot be aimed")
    return lb, d / np.linalg.norm(d)


def _rest_twist(rest: RestData, e, b: int, d: np.ndarray, bone_map, index, facing_to_arm, warnings):
    """``(kind 0/1/2, rest secondary (3,) ⊥ d, twist joint indices)`` of mapped bone ``b``."""
    name = rest.bone_names[b]
    tw = e.twist
    if tw is None:
        return 0, np.zeros(3), ()
    if tw.kind == "line":
        names = [bone_map.get(n, n) for n in tw.bones]
        if not all(n in index for n in names):
            warnings.append(f"{name}: twist bones {', '.join(tw.bones)} not all in the rig; swing only")
            return 0, np.zeros(3), ()
        sec, kind = rest.heads[index[names[1]]] - rest.heads[index[names[0]]], 1
    else:
        sec, kind = facing_to_arm @ np.asarray(tw.rest_bend, dtype=np.float64), 2
    sec = sec - np.dot(sec, d) * d
    if np.linalg.norm(sec) < 1e-6:
        warnings.append(f"{name}: twist reference is parallel to the bone; swing only")
        return 0, np.zeros(3), ()
    return kind, sec / np.linalg.norm(sec), tuple(J[j] for j in tw.joints)


def _spine_chain(rest: RestData, entries, mapped: np.ndarray, mapped_parent: np.ndarray, warnings):
    """``(chain bone indices bottom → top, cumulative twist shares, (pelvis m, chest m))`` or an empty chain.

    The pelvis is the mapped bone twisted by the hip line, the chest the one twisted by the shoulder
    line; the chain runs from the pelvis's child on the way to the chest up to the bone the neck and
    shoulder bones hang from (the chest itself or an unmapped bone above it). Each chain bone's share
    is :data:`SPINE_TWIST_PROFILE` at the height of its tail.
    """
    empty = (np.zeros(0, dtype=np.intp), np.zeros(0), (-1, -1))
    lines = {m: e.twist.joints for m, e in enumerate(entries) if e.twist is not None and e.twist.kind == "line"}
    pel = next((m for m, j in lines.items() if j == ("HipRight", "HipLeft")), None)
    che = next((m for m, j in lines.items() if j == ("ShoulderRight", "ShoulderLeft")), None)
    if pel is None or che is None or not _is_descendant(rest.parents, int(mapped[che]), int(mapped[pel])):
        return empty
    top = int(mapped[che])
    tops = {int(rest.parents[mapped[k]]) for k in range(len(mapped)) if mapped_parent[k] == che}
    if len(tops) == 1:
        t = tops.pop()
        if t == top or _is_descendant(rest.parents, t, top):
            top = t
    chain, b = [], top
    while b >= 0 and b != mapped[pel]:
        chain.append(b)
        b = int(rest.parents[b])
    chain = chain[::-1]
    mapped_set = set(mapped.tolist())
    if any(c in mapped_set and c != mapped[che] for c in chain) or len(chain) < 2:
        return empty
    chain_set = set(chain) - {top}
    for k in range(len(mapped)):  # another mapped bone hanging off a lower chain bone would be carried off
        p = int(rest.parents[mapped[k]])
        while p >= 0 and p not in mapped_set and p not in chain_set and p != top:
            p = int(rest.parents[p])
        if p in chain_set and k != che:
            warnings.append(f"{rest.bone_names[mapped[k]]}: hangs off the spine chain; the chest twist is not spread")
            return empty
    share = _height_shares(rest, chain, SPINE_TWIST_PROFILE)
    if share is None:
        return empty
    return np.array(chain, dtype=np.intp), share, (pel, che)


def _height_shares(rest: RestData, chain, profile) -> np.ndarray | None:
    """Cumulative twist shares ``(C,)`` of ``chain`` (rig bones bottom → top): ``profile`` at the height of each
    bone's tail between the first bone's head and the last one's tail (the last is 1); None when flat."""
    up = np.linalg.inv(rest.object_matrix[:3, :3]) @ np.array([0.0, 0.0, 1.0])
    up /= np.linalg.norm(up)
    z0 = float(rest.heads[chain[0]] @ up)
    z1 = float(rest.tails[chain[-1]] @ up)
    if z1 - z0 <= 1e-9:
        return None
    xs, ys = zip(*profile)
    share = np.interp([(float(rest.tails[c] @ up) - z0) / (z1 - z0) for c in chain], xs, ys)
    share[-1] = 1.0
    return share


def _head_chain(rest: RestData, entries, mapped: np.ndarray, mapped_parent: np.ndarray):
    """``(mapped positions bottom → top, the share of the head twist each reaches)`` of the neck–head chain: the
    mapped bones led by :data:`HEAD_LEADS` joints, each the mapped child of the one before; empty without."""
    empty = (np.zeros(0, dtype=np.intp), np.zeros(0))
    chain = [m for m, e in enumerate(entries) if e.lead and e.lead[0] in HEAD_LEADS]
    if not chain or any(mapped_parent[b] != a for a, b in zip(chain, chain[1:])):
        return empty
    cum = np.ones(1) if len(chain) == 1 else _height_shares(rest, [int(mapped[m]) for m in chain],
                                                            HEAD_TWIST_PROFILE)
    if cum is None:
        return empty
    return np.array(chain, dtype=np.intp), cum


def bind(rest: RestData, preset: Preset, bone_map: Mapping[str, str] | None = None) -> RetargetRig:
    """Resolve ``preset`` onto ``rest`` (``bone_map`` preset name → rig name; detected when None).

    Raises ``RigError`` when a required bone is missing or a mapped bone has
    no usable rest direction.
    """
    if bone_map is None:
        bone_map, _ = resolve(preset, rest.bone_names)
    bone_map = dict(bone_map)
    index = {n: i for i, n in enumerate(rest.bone_names)}
    missing = [b.bone for b in preset.bones if b.required and bone_map.get(b.bone) not in index]
    if missing:
        raise RigError(f"armature {rest.name!r} lacks bone(s) {', '.join(missing)} that preset {preset.name!r} "
                       "needs; pick another preset or map them by hand")
    entries = sorted((b for b in preset.bones if bone_map.get(b.bone) in index), key=lambda b: index[bone_map[b.bone]])
    mapped = np.array([index[bone_map[b.bone]] for b in entries], dtype=np.intp)
    if len(mapped) == 0:
        raise RigError(f"preset {preset.name!r} maps none of armature {rest.name!r}'s bones")
    if len(set(mapped.tolist())) != len(mapped):
        raise RigError(f"preset {preset.name!r}: two entries map onto the same bone of {rest.name!r}")
    warnings: list[str] = []
    rot = rest.rest_matrices[:, :3, :3]
    rest_quat = quat_from_matrix(rot)
    facing = _facing_frame(rest, preset, bone_map)
    obj3 = rest.object_matrix[:3, :3]
    if abs(np.linalg.det(obj3)) < 1e-12:
        raise RigError(f"armature {rest.name!r} has a degenerate object transform (zero scale); apply a scale")
    world_to_arm = np.linalg.inv(obj3)
    facing_to_arm = world_to_arm @ facing
    mapped_set = set(mapped.tolist())
    driver = np.full(len(rest.bone_names), -1, dtype=np.intp)
    pos_in_mapped = {b: m for m, b in enumerate(mapped.tolist())}
    for b in range(len(rest.bone_names)):
        if b in pos_in_mapped:
            driver[b] = pos_in_mapped[b]
        elif rest.parents[b] >= 0:
            driver[b] = driver[rest.parents[b]]
    mapped_parent = np.array([driver[rest.parents[b]] if rest.parents[b] >= 0 else -1 for b in mapped],
                             dtype=np.intp)

    rest_dir, lead_bones, rest_sec, twist_kind, twist_joints, transform = [], [], [], [], [], []
    for e, b in zip(entries, mapped):
        lb, d = _rest_direction(rest, e, b, bone_map, index, mapped_set, warnings)
        kind, sec, tj = _rest_twist(rest, e, b, d, bone_map, index, facing_to_arm, warnings)
        # Non-humanoid: captured direction → remap (facing frame) → angle away from neutral × gain, applied to d.
        tr = None
        if e.remap is not None or e.neutral is not None or e.gain != 1.0:
            d_face = np.linalg.solve(facing_to_arm, d)
            d_face /= np.linalg.norm(d_face)
            neutral = d_face if e.neutral is None else np.asarray(e.neutral, float) / np.linalg.norm(e.neutral)
            tr = (facing, None if e.remap is None else np.asarray(e.remap, float), neutral, float(e.gain), d_face)
        rest_dir.append(d)
        lead_bones.append(lb)
        rest_sec.append(sec)
        twist_kind.append(kind)
        twist_joints.append(tj)
        transform.append(tr)
    chain, share, ends = _spine_chain(rest, entries, mapped, mapped_parent, warnings)
    head_chain, head_share = _head_chain(rest, entries, mapped, mapped_parent)
    return RetargetRig(
        rest=rest, preset=preset, bone_map=bone_map, mapped=mapped, entries=entries,
        base_joints=[tuple(J[j] for j in e.base) for e in entries],
        lead_joints=[tuple(J[j] for j in e.lead) for e in entries],
        lead_bones=lead_bones, mapped_parent=mapped_parent, rest_quat=rest_quat,
        rest_dir=np.array(rest_dir), twist_kind=np.array(twist_kind, dtype=np.int8), twist_joints=twist_joints,
        rest_secondary=np.array(rest_sec), transform=transform, facing=facing, world_to_armature=world_to_arm,
        warnings=warnings, spine_chain=chain, spine_share=share, spine_ends=ends,
        head_chain=head_chain, head_share=head_share,
    )




def bind_preset(rest: RestData, preset: str = "auto") -> tuple[RetargetRig, MatchReport]:
    """The one way a rig gets its preset: ``"auto"`` (or empty) detects it, else the named preset or file.

    Returns the bound rig (``rig.preset``, ``rig.bone_map``) and how the names matched (``prefix``, score).
    """
    if preset in ("", "auto"):
        chosen, bone_map, match = auto_detect(rest.bone_names)
    else:
        chosen = load_preset(preset)
        bone_map, match = resolve(chosen, rest.bone_names)
    return bind(rest, chosen, bone_map), match

# ---------------------------------------------------------------- solving


def _pick(joints: np.ndarray, usable: np.ndarray, candidates: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The first usable joint of ``candidates`` per frame: ``(positions (N, 3), ok (N,))``."""
    pos = joints[:, candidates[0]]
    ok = usable[:, candidates[0]]
    if len(candidates) == 1:
        return pos, ok
    ok = ok.copy()
    for j in candidates[1:]:
        take = ~ok & usable[:, j]
        if take.any():
            pos = np.where(take[:, None], joints[:, j], pos)
            ok |= take
    return pos, ok


def _fade(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.clip((x - lo) / (hi - lo), 0.0, 1.0)


def _apply_transform(tr, t_world: np.ndarray) -> np.ndarray:
    facing, remap, neutral, gain, d_face = tr
    t = t_world @ facing  # world → facing frame (facing is orthonormal)
    if remap is not None:
        t = t @ remap.T
    t, _ = unit_and_norm(t)
    q = quat_between(np.broadcast_to(neutral, t.shape), t)
    if gain != 1.0:
        angle = 2.0 * np.arctan2(np.linalg.norm(q[:, 1:], axis=-1), q[:, 0])
        axis, _ = unit_and_norm(q[:, 1:])
        axis = np.where(np.isfinite(axis), axis, 0.0)
        q = quat_from_axis_angle(axis, gain * angle)
    return quat_rotate(q, np.broadcast_to(d_face, t.shape)) @ facing.T


def _apply_twist(rig: RetargetRig, m: int, joints: np.ndarray, usable: np.ndarray, t: np.ndarray, ok: np.ndarray,
                 q: np.ndarray) -> np.ndarray:
    """Turn ``q (N, 4)`` about the target direction ``t (N, 3)`` (armature space) so the rest secondary
    direction of mapped bone ``m`` meets the captured one; faded where the secondary is undefined."""
    tj = rig.twist_joints[m]
    if rig.twist_kind[m] == 1:  # a line between two joints
        u = joints[:, tj[1]] - joints[:, tj[0]]
        okt = usable[:, tj[0]] & usable[:, tj[1]]
    else:  # the bend of a hinge: the part of middle → end perpendicular to base → middle
        a = joints[:, tj[1]] - joints[:, tj[0]]
        c = joints[:, tj[2]] - joints[:, tj[1]]
        an, _ = unit_and_norm(a)
        u = c - (c * an).sum(-1, keepdims=True) * an
        bend = np.arctan2(np.linalg.norm(cross3(a, c), axis=-1), (a * c).sum(-1))
        okt = usable[:, tj[0]] & usable[:, tj[1]] & usable[:, tj[2]]
    tr = rig.transform[m]
    if tr is not None and tr[1] is not None:
        facing, remap = tr[0], tr[1]
        u = ((u @ facing) @ remap.T) @ facing.T
    u = u @ rig.world_to_armature.T
    u_perp = u - (u * t).sum(-1, keepdims=True) * t
    upn = np.linalg.norm(u_perp, axis=-1)
    if rig.twist_kind[m] == 1:
        un = np.linalg.norm(u, axis=-1)
        w = _fade(upn / np.where(un > 0, un, 1.0), *LINE_FADE)
    else:
        w = _fade(np.degrees(bend), *HINGE_FADE_DEG)
    w = np.where(okt & ok & np.isfinite(w) & (upn > 1e-9), w, 0.0)
    s0 = quat_rotate(q, rig.rest_secondary[m])
    s0 = s0 - (s0 * t).sum(-1, keepdims=True) * t
    phi = np.arctan2((cross3(s0, u_perp) * t).sum(-1), (s0 * u_perp).sum(-1))  # atan2: exact near 0 and π
    phi = np.where(np.isfinite(phi), phi, 0.0)
    return quat_multiply(quat_from_axis_angle(t, w * phi), q)


def _hold_or_rest(basis: np.ndarray, ok: np.ndarray, pf: tuple[int, int], missing: str,
                  start: np.ndarray | None) -> np.ndarray:
    """Local rotations ``(N, K, 4)`` where ``ok (N, K)`` is False replaced by the last valid one along the
    frames (``missing="hold"``; before any, ``start (P, K, 4)`` or rest) or by rest (``missing="rest"``)."""
    P, F = pf
    K = basis.shape[1]
    bas = basis.reshape(P, F, K, 4)
    okpf = ok.reshape(P, F, K)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    if missing == "hold":
        idx = np.maximum.accumulate(np.where(okpf, np.arange(F)[None, :, None], -1), axis=1)
        held = np.take_along_axis(bas, np.maximum(idx, 0)[..., None], axis=1)
        first = np.broadcast_to(identity, (P, K, 4)) if start is None else start
        bas = np.where((idx >= 0)[..., None], held, first[:, None])
    else:
        bas = np.where(okpf[..., None], bas, identity)
    return bas.reshape(P * F, K, 4)


@dataclass
class RetargetResult:
    """``local (P, F, B, 4)`` rotation_quaternion per rig bone; ``world (P, F, M, 4)`` each mapped bone's
    rotation from rest in armature space; ``valid (P, F, M)`` whether the bone was driven this frame."""

    local: np.ndarray
    world: np.ndarray
    valid: np.ndarray


def _prepare(rig: RetargetRig, joints, states, yaw_correction, missing: str, min_state: int):
    """Validate and flatten the inputs: ``(joints (N, 25, 3) in character space, usable (N, 25), (P, F), lead)``."""
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape[-2:] != (NUM_JOINTS, 3):
        raise ConfigError(f"retarget: joints must be (..., {NUM_JOINTS}, 3), got {joints.shape}")
    if missing not in ("hold", "rest"):
        raise ConfigError(f"retarget: missing must be 'hold' or 'rest', got {missing!r}")
    lead_shape = joints.shape[:-2]
    if len(lead_shape) > 2:
        raise ConfigError(f"retarget: joints must be (P, F, 25, 3) at most, got {joints.shape}")
    P, F = (1,) * (2 - len(lead_shape)) + lead_shape
    joints = joints.reshape(P * F, NUM_JOINTS, 3)
    usable = np.isfinite(joints).all(-1)
    if states is not None:
        st = np.asarray(states)
        if st.shape != lead_shape + (NUM_JOINTS,):
            raise ConfigError(f"retarget: states must be {lead_shape + (NUM_JOINTS,)}, got {st.shape}")
        usable &= st.reshape(P * F, NUM_JOINTS) >= min_state
    if yaw_correction is not None:
        yc = np.broadcast_to(np.asarray(yaw_correction, dtype=np.float64), lead_shape).reshape(P * F)
        if np.any(yc != 0):
            joints = rotate_about_z(joints, yc[:, None])
    return joints, usable, (P, F), lead_shape


def _spine_twist(rig: RetargetRig, Qw: np.ndarray) -> np.ndarray:
    """Locals ``(N, C, 4)`` of the spine chain that spread the chest's twist from the pelvis (about the
    world vertical) over it by ``rig.spine_share``. Each chain bone turns about its own axis (head →
    tail), so every head stays where the solve put it, and the chain's top keeps the chest's solved
    rotation: the neck, the shoulders and the arms are exactly as without the spread."""
    pel, che = rig.spine_ends
    up, above, bone_axes, share_above, share_below, rest_conj, rest_q = _spine_constants(rig)
    qp, qc = Qw[:, pel], Qw[:, che]
    rel = quat_multiply(qc, quat_conjugate(qp))
    delta = 2.0 * np.arctan2(rel[:, 1:] @ up, rel[:, 0])
    delta = (delta + np.pi) % (2.0 * np.pi) - np.pi
    # Every chain bone at once: its base (the pelvis below the chest bone, the chest from it on) turned
    # about its own axis by its share; its local rotation is relative to the chain bone below it.
    base = np.where(above[:, None], qc[:, None], qp[:, None])                          # (N, C, 4)
    axis, _ = unit_and_norm(quat_rotate(base, bone_axes))
    angle = np.where(above, share_above * delta[:, None], share_below * delta[:, None])
    q = quat_multiply(quat_from_axis_angle(axis, angle), base)
    prev = np.concatenate([qp[:, None], q[:, :-1]], axis=1)
    return quat_multiply(quat_multiply(rest_conj, quat_multiply(quat_conjugate(prev), q)), rest_q)


def _spine_constants(rig: RetargetRig) -> tuple[np.ndarray, ...]:
    """The spine chain's per-rig constants for ``_spine_twist``, computed once per rig: ``(up (3,) world +Z in
    armature space, above (C,) the bone is the chest bone or above it, rest axes (C, 3) head → tail,
    share − 1 (C,), share (C,), conjugated rest quaternions (C, 4), rest quaternions (C, 4))``."""
    cached = rig.__dict__.get("_spine_constants")
    if cached is None:
        chain = rig.spine_chain
        above = np.logical_or.accumulate(chain == int(rig.mapped[rig.spine_ends[1]]))
        share = np.asarray(rig.spine_share, dtype=np.float64)
        rest_q = rig.rest_quat[chain]
        up = rig.world_to_armature @ np.array([0.0, 0.0, 1.0])
        cached = (up / np.linalg.norm(up), above, rig.rest.tails[chain] - rig.rest.heads[chain], share - 1.0, share,
                  quat_conjugate(rest_q), rest_q)
        rig.__dict__["_spine_constants"] = cached
    return cached


def _result(rig: RetargetRig, Qw, basis, valid, pf, lead_shape, initial) -> RetargetResult:
    P, F = pf
    M, B = len(rig.mapped), len(rig.rest.bone_names)
    basis = hemisphere_continuous(basis.reshape(P, F, M, 4), initial, axis=1)
    local = np.zeros((P, F, B, 4))
    local[..., 0] = 1.0
    local[:, :, rig.mapped] = basis
    if len(rig.spine_chain):
        chain = hemisphere_continuous(_spine_twist(rig, Qw).reshape(P, F, -1, 4), None, axis=1)
        local[:, :, rig.spine_chain] = chain
    return RetargetResult(local.reshape(*lead_shape, B, 4), Qw.reshape(*lead_shape, M, 4),
                          valid.reshape(*lead_shape, M))


def retarget_frames(rig: RetargetRig, joints: np.ndarray, states: np.ndarray | None = None, *,
                    yaw_correction: np.ndarray | None = None, missing: str = "hold", min_state: int = 1,
                    initial: np.ndarray | None = None, head_twist: np.ndarray | None = None) -> RetargetResult:
    """Retarget canonical bodies ``joints (P, F, 25, 3)`` (Blender world, metres) onto ``rig``.

    ``states (P, F, 25)`` (None: all tracked); joints below ``min_state`` or
    non-finite are unusable. ``yaw_correction (P, F)`` radians =
    filtered − raw yaw: captured directions are turned by it about +Z into
    character space (docs/DESIGN.md#yaw). A bone whose segment is unusable holds its
    last local rotation along the frames (``missing="hold"``; ``initial
    (P, M, 4)`` is the rotation before the first frame) or returns to rest
    (``missing="rest"``). Leading shapes ``(F, 25, 3)`` and ``(25, 3)`` are
    accepted too and come back without the missing axes. ``head_twist (P, F)``
    radians (None: none) turns the neck–head chain on top of what the captured
    directions give, shared over it by ``rig.head_share``, each bone about its own
    axis so far that its line square to the axis yaws by its share (seen from
    above; docs/DESIGN.md#torso-drive).

    Bones are solved level by level of the mapped hierarchy (every bone of
    a level at once); ``_retarget_frames_per_bone`` is the same bone by bone,
    kept as the reference the tests compare against.
    """
    joints, usable, pf, lead_shape = _prepare(rig, joints, states, yaw_correction, missing, min_state)
    P, F = pf
    N, M = P * F, len(rig.mapped)
    head = None
    if head_twist is not None and len(rig.head_chain):
        head = np.broadcast_to(np.asarray(head_twist, dtype=np.float64), lead_shape).reshape(N)
    if initial is not None:
        initial = np.asarray(initial, dtype=np.float64).reshape(P, M, 4)
    # A dummy joint (index 25, never usable) pads candidate lists of different lengths.
    joints = np.concatenate([joints, np.full((N, 1, 3), np.nan)], axis=1)
    usable = np.concatenate([usable, np.zeros((N, 1), dtype=bool)], axis=1)
    plan = _level_plan(rig)
    up = plan.up
    t_all, ok_all, twist = _directions(rig, plan, joints, usable)
    Qw = np.zeros((N, M + 1, 4))
    Qw[:, M, 0] = 1.0  # slot M: the identity, "parent" of root bones
    basis = np.zeros((N, M, 4))
    valid = np.zeros((N, M), dtype=bool)
    plain = None if head is None else Qw.copy()  # the rotations without the head twist (its chain swings from them)
    for lv, sl in zip(rig.levels, plan.slices):
        qp = Qw[:, lv.parent_slot]                       # (N, K, 4)
        headed = head is not None and lv.headed
        qs = np.where((lv.head_share > 0)[:, None], plain[:, lv.parent_slot], qp) if headed else qp
        t, ok = t_all[:, sl], ok_all[:, sl]
        q = quat_multiply(quat_between(quat_rotate(qs, lv.rest_dir), t), qs)
        if lv.twisted:
            q = _apply_twist_level(lv, t, q, twist[0][:, sl], twist[1][:, sl])
        if headed:  # each bone of the chain reaches its share of the head twist about its own axis
            plain[:, lv.index] = q
            tilt = np.ascontiguousarray(t) @ up
            q = quat_multiply(quat_from_axis_angle(t, _yaw_about_axis(head[:, None] * lv.head_share, tilt)), q)
        # basis = r⁻¹ ⊗ Qp⁻¹ ⊗ Q ⊗ r, the outer sandwich as one orthogonal 4×4 matrix per bone.
        bas = np.einsum("nkj,kij->nki", quat_multiply(quat_conjugate(qp), q), lv.sandwich)
        if not ok.all():
            start = None if initial is None else initial[:, lv.index]
            bas = _hold_or_rest(bas, ok, pf, missing, start)
            q = np.where(ok[..., None], q, quat_multiply(qp, np.einsum("nkj,kji->nki", bas, lv.sandwich)))
        Qw[:, lv.index] = q
        if plain is not None and not headed:
            plain[:, lv.index] = q
        basis[:, lv.index] = bas
        valid[:, lv.index] = ok
    return _result(rig, Qw[:, :M], basis, valid, pf, lead_shape, initial)


def _yaw_about_axis(yaw: np.ndarray, cos_tilt: np.ndarray) -> np.ndarray:
    """The turn (radians) about an axis tilted from the vertical (``cos_tilt`` of the angle) that turns the
    horizontal line square to it by ``yaw`` as seen from above: ``tan θ = tan yaw / cos tilt`` (a head leaning
    20° forward turns 31° about its own axis for its ear line to yaw 30°). The tilt counts up to 60°."""
    c = np.maximum(cos_tilt, 0.5)
    return np.arctan2(np.sin(yaw), np.cos(yaw) * c)


@dataclass
class _LevelPlan:
    """Every mapped bone in level order (level after level, ``rig.levels``), for the parts of the solve that
    do not depend on the parents' rotations: those run once over all bones, not level by level.
    ``slices`` each level's bones in that order; ``up`` world +Z in armature space."""

    slices: list
    base: np.ndarray           # (M, C) candidate joints, padded with the dummy joint 25
    lead: np.ndarray
    columns: np.ndarray        # (M,) 0 … M−1
    rest_dir: np.ndarray       # (M, 3)
    twist_joints: np.ndarray   # (M, 3)
    twist_line: np.ndarray     # (M,)
    twist_hinge: np.ndarray    # (M,)
    transforms: list           # [(position, transform)]
    remaps: list               # [(position, facing, remap)]
    twisted: list              # the slices of the levels with a twisted bone
    up: np.ndarray


def _level_plan(rig: RetargetRig) -> _LevelPlan:
    """``rig``'s ``_LevelPlan``, built once per rig."""
    plan = rig.__dict__.get("_level_plan")
    if plan is not None:
        return plan
    levels = rig.levels
    slices, at = [], 0
    for lv in levels:
        slices.append(slice(at, at + len(lv.index)))
        at += len(lv.index)

    def stacked(name):
        return np.concatenate([getattr(lv, name) for lv in levels]) if levels else np.zeros(0)

    def padded(name):
        width = max(getattr(lv, name).shape[1] for lv in levels)
        return np.concatenate([np.pad(getattr(lv, name), ((0, 0), (0, width - getattr(lv, name).shape[1])),
                                      constant_values=NUM_JOINTS) for lv in levels])

    A = rig.world_to_armature
    up, _ = unit_and_norm(A @ np.array([0.0, 0.0, 1.0]))
    twist_kind = stacked("twist_kind")
    transforms = [(sl.start + k, tr) for lv, sl in zip(levels, slices) for k, tr in lv.transforms]
    plan = _LevelPlan(
        slices=slices, base=padded("base"), lead=padded("lead"), columns=np.arange(at),
        rest_dir=stacked("rest_dir"), twist_joints=stacked("twist_joints"), twist_line=twist_kind == 1,
        twist_hinge=twist_kind == 2, transforms=transforms,
        remaps=[(k, tr[0], tr[1]) for k, tr in transforms if tr[1] is not None],
        twisted=[sl for lv, sl in zip(levels, slices) if lv.twisted], up=up)
    rig.__dict__["_level_plan"] = plan
    return plan


def _pick_level(joints: np.ndarray, usable: np.ndarray, candidates: np.ndarray, columns: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """First usable candidate per bone: ``candidates (K, C)`` → ``(positions (N, K, 3), ok (N, K))``
    (``columns``: ``0 … K−1``)."""
    if candidates.shape[1] == 1:
        c = candidates[:, 0]
        return joints[:, c], usable[:, c]
    cand_ok = usable[:, candidates]                      # (N, K, C)
    first = np.argmax(cand_ok, axis=-1)                  # (N, K)
    chosen = candidates[columns, first]                  # (N, K)
    pos = joints[np.arange(len(joints))[:, None], chosen]
    return pos, cand_ok.any(axis=-1)


def _per_level(x: np.ndarray, slices, matrix: np.ndarray) -> np.ndarray:
    """``x (N, M, 3) @ matrix`` one level at a time: each level's product is the one its own ``(N, K, 3)``
    array gave when levels were solved one by one (a matrix product's last bits depend on its shape)."""
    out = np.zeros(x.shape)  # bones of levels not in ``slices`` stay 0 (nothing reads them)
    for sl in slices:
        out[:, sl] = np.ascontiguousarray(x[:, sl]) @ matrix
    return out


def _directions(rig: RetargetRig, plan: _LevelPlan, joints, usable):
    """What the solve needs of the captured body before any parent's rotation, every bone at once:
    ``(t (N, M, 3) the unit target directions in armature space (rest where unusable), ok (N, M) the bone
    is driven, (u_perp (N, M, 3), w (N, M)) the captured secondary direction square to t and its weight)``."""
    base, ok_b = _pick_level(joints, usable, plan.base, plan.columns)
    lead, ok_l = _pick_level(joints, usable, plan.lead, plan.columns)
    seg = lead - base
    length = vector_norm(seg)
    for k, tr in plan.transforms:
        seg[:, k] = _apply_transform(tr, seg[:, k])
    t, _ = unit_and_norm(_per_level(seg, plan.slices, rig.world_to_armature.T))
    ok = ok_b & ok_l & (length > MIN_SEGMENT)
    t = np.where(ok[..., None], t, plan.rest_dir)
    if not plan.twisted:
        return t, ok, (None, None)
    tj = plan.twist_joints
    j0, j1, j2 = joints[:, tj[:, 0]], joints[:, tj[:, 1]], joints[:, tj[:, 2]]
    line, hinge = plan.twist_line, plan.twist_hinge
    a = j1 - j0
    c = j2 - j1
    an, _ = unit_and_norm(a)
    u = np.where(line[:, None], a, c - np.add.reduce(c * an, axis=-1, keepdims=True) * an)
    okt = usable[:, tj[:, 0]] & usable[:, tj[:, 1]] & (usable[:, tj[:, 2]] | line)
    for k, facing, remap in plan.remaps:
        u[:, k] = ((u[:, k] @ facing) @ remap.T) @ facing.T
    u = _per_level(u, plan.twisted, rig.world_to_armature.T)
    u_perp = u - np.add.reduce(u * t, axis=-1, keepdims=True) * t
    upn = vector_norm(u_perp)
    un = vector_norm(u)
    w_line = _fade(upn / np.where(un > 0, un, 1.0), *LINE_FADE)
    bend = np.arctan2(vector_norm(cross3(a, c)), np.add.reduce(a * c, axis=-1))
    w_hinge = _fade(np.degrees(bend), *HINGE_FADE_DEG)
    w = np.where(line, w_line, np.where(hinge, w_hinge, 0.0))
    w = np.where(okt & ok & np.isfinite(w) & (upn > 1e-9), w, 0.0)
    return t, ok, (u_perp, w)


def _apply_twist_level(lv, t, q, u_perp, w) -> np.ndarray:
    """``_apply_twist`` for every bone of a level at once (bones without a twist get weight 0), from the
    captured secondary directions and weights ``_directions`` found."""
    s0 = quat_rotate(q, lv.rest_secondary)
    s0 = s0 - np.add.reduce(s0 * t, axis=-1, keepdims=True) * t
    phi = np.arctan2(np.add.reduce(cross3(s0, u_perp) * t, axis=-1), np.add.reduce(s0 * u_perp, axis=-1))
    phi = np.where(np.isfinite(phi), phi, 0.0)  # atan2: exact near 0 and π
    return quat_multiply(quat_from_axis_angle(t, w * phi), q)


def _retarget_frames_per_bone(rig: RetargetRig, joints: np.ndarray, states: np.ndarray | None = None, *,
                              yaw_correction: np.ndarray | None = None, missing: str = "hold", min_state: int = 1,
                              initial: np.ndarray | None = None) -> RetargetResult:
    """``retarget_frames`` solved one bone at a time: the plain reference implementation."""
    joints, usable, pf, lead_shape = _prepare(rig, joints, states, yaw_correction, missing, min_state)
    P, F = pf
    N, M = P * F, len(rig.mapped)
    A = rig.world_to_armature
    Qw = np.zeros((N, M, 4))
    basis = np.zeros((N, M, 4))
    valid = np.zeros((N, M), dtype=bool)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    if initial is not None:
        initial = np.asarray(initial, dtype=np.float64).reshape(P, M, 4)
    for m in range(M):
        mp = rig.mapped_parent[m]
        qp = np.broadcast_to(identity, (N, 4)) if mp < 0 else Qw[:, mp]
        base, ok_b = _pick(joints, usable, rig.base_joints[m])
        lead, ok_l = _pick(joints, usable, rig.lead_joints[m])
        seg = lead - base
        if rig.transform[m] is not None:
            seg = _apply_transform(rig.transform[m], seg)
        t, _ = unit_and_norm(seg @ A.T)
        ok = ok_b & ok_l & (np.linalg.norm(lead - base, axis=-1) > MIN_SEGMENT)
        t = np.where(ok[:, None], t, rig.rest_dir[m])
        q = quat_multiply(quat_between(quat_rotate(qp, rig.rest_dir[m]), t), qp)
        if rig.twist_kind[m]:
            q = _apply_twist(rig, m, joints, usable, t, ok, q)
        sandwich = rig.sandwich[m]
        bas = quat_multiply(quat_conjugate(qp), q) @ sandwich.T
        if not ok.all():
            bas = _hold_or_rest(bas[:, None], ok[:, None], pf, missing,
                                None if initial is None else initial[:, m:m + 1])[:, 0]
            q = quat_multiply(qp, bas @ sandwich)
        Qw[:, m] = q
        basis[:, m] = bas
        valid[:, m] = ok
    return _result(rig, Qw, basis, valid, pf, lead_shape, initial)


class Retargeter:
    """Live retargeting of several performers onto one rig, a frame at a time; holds lost bones.

    >>> # r = Retargeter(bind(rest, load_preset("mixamo"))); quats = r.solve(joints (P, 25, 3), states (P, 25))
    """

    def __init__(self, rig: RetargetRig, *, missing: str = "hold", min_state: int = 1):
        self.rig = rig
        self.missing = missing
        self.min_state = min_state
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        self._last = None

    def solve(self, joints: np.ndarray, states: np.ndarray | None = None,
              yaw_correction: np.ndarray | None = None) -> np.ndarray:
        """``joints (P, 25, 3)`` world → local quaternions ``(P, B, 4)``."""
        joints = np.asarray(joints, dtype=np.float64)
        single = joints.ndim == 2
        j = joints.reshape(-1, 1, NUM_JOINTS, 3)
        P = j.shape[0]
        s = None if states is None else np.asarray(states).reshape(P, 1, NUM_JOINTS)
        yc = None if yaw_correction is None else np.asarray(yaw_correction, dtype=np.float64).reshape(P, 1)
        init = self._last if self._last is not None and self._last.shape[0] == P else None
        res = retarget_frames(self.rig, j, s, yaw_correction=yc, missing=self.missing, min_state=self.min_state,
                              initial=init)
        self._last = res.local[:, 0][:, self.rig.mapped]
        return res.local[0, 0] if single else res.local[:, 0]


def mapped_world(rig: RetargetRig, local: np.ndarray) -> np.ndarray:
    """Each mapped bone's rotation from rest in armature space ``(M, 4)`` that locals ``local (B, 4)`` mean:
    mapped bones chained through their mapped parents with unmapped bones between at rest, except the
    chest, whose rotation is that of the top of its spine chain (the chain shares its twist; the bones
    above it follow the top)."""
    local = np.asarray(local, dtype=np.float64)
    r = rig.rest_quat[rig.mapped]
    own = quat_multiply(quat_multiply(r, local[rig.mapped]), quat_conjugate(r))  # rotation from rest, own
    M = len(rig.mapped)
    Q = np.zeros((M + 1, 4))
    Q[M, 0] = 1.0
    pel, che = rig.spine_ends
    for lv in rig.levels:
        Q[lv.index] = quat_multiply(Q[lv.parent_slot], own[lv.index])
        if che >= 0 and len(rig.spine_chain) and che in lv.index:
            q = Q[pel]
            for b in rig.spine_chain:
                rb = rig.rest_quat[b]
                q = quat_multiply(q, quat_multiply(quat_multiply(rb, local[b]), quat_conjugate(rb)))
            Q[che] = q
    return Q[:M]


def forward_kinematics(rest: RestData, local: np.ndarray, root_location: np.ndarray | None = None,
                       root_index: int | None = None) -> np.ndarray:
    """Pose matrices in armature space ``(..., B, 4, 4)`` from local quaternions ``(..., B, 4)`` (numpy FK).

    ``pose[b] = pose[parent] · rest[parent]⁻¹ · rest[b] · basis[b]``; ``root_location (..., 3)``
    is the basis translation of bone ``root_index`` (armature units, its rest frame).
    """
    local = np.asarray(local, dtype=np.float64)
    shape = local.shape[:-2]
    B = len(rest.bone_names)
    basis = np.zeros((*shape, B, 4, 4))
    basis[..., :3, :3] = matrix_from_quat(local)
    basis[..., 3, 3] = 1.0
    if root_location is not None and root_index is not None:
        basis[..., root_index, :3, 3] = root_location
    pose = np.zeros_like(basis)
    relative = rest.parent_relative()  # a root's is I · rest[b] already
    for b, p in enumerate(rest.parents.tolist()):
        pose[..., b, :, :] = (relative[b] if p < 0 else pose[..., p, :, :] @ relative[b]) @ basis[..., b, :, :]
    return pose


__all__ = [
    "RetargetRig", "bind", "bind_preset", "RetargetResult", "retarget_frames", "Retargeter", "forward_kinematics", "MIN_SEGMENT",
    "mapped_world", "SPINE_TWIST_PROFILE", "HEAD_TWIST_PROFILE",
]
