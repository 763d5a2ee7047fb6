"""Blender IK on the five chains (SPEC §9): set-up, per-frame targets, removal that leaves the rig as it was.

``IKRig.setup()`` adds, for every IK chain of the preset, an empty target (and
pole) in a collection of the add-on's own and a ``KinematicConstraint`` on the
chain's tip bone, and applies the preset's range-of-motion table as Blender's
per-bone IK limits. Everything it changes on the user's rig is remembered on
the armature object (``KR_IK_STATE``) so ``remove()`` — also after a reload —
puts every limit back, deletes the constraints, the empties and the
collection, and leaves no trace. ``apply()`` places the targets that
``core.ik.IKTargets`` computed and curls the fingers. ``bake_visual()`` runs a
whole retargeted take through the constraints and returns the visual result
as plain FK rotations (for export), in bulk.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass

import bpy
import numpy as np

from ..core.ik import CHAINS, FINGERS, IKSettings, IKTargets, flat_on_floor
from ..core.limits import clamp_rotations, limit_table
from ..core.retarget import forward_kinematics, quat_from_matrix, rotate_about_z
from ..core.skeleton import J
from ..errors import RigError

CONSTRAINT_NAME = "KR IK"
STATE_KEY = "KR_IK_STATE"
_SIDE = {"left": re.compile(r"(^|[^a-z])(left|l)([^a-z]|$)|\.l$|_l$", re.I),
         "right": re.compile(r"(^|[^a-z])(right|r)([^a-z]|$)|\.r$|_r$", re.I)}


def collection_name(obj: bpy.types.Object) -> str:
    return f"Kinect IK {obj.name}"


@dataclass
class ChainBones:
    """One chain on the rig: its bones from base to tip (names) and rest lengths in metres."""

    name: str
    bones: list[str]
    upper: float
    lower: float


def finger_bones(bone_names, side: str) -> dict[str, list[str]]:
    """Finger bones by finger for one hand, found by name (Mixamo, Rigify, Unreal spellings), base first."""
    out: dict[str, list[str]] = {f: [] for f in FINGERS}
    for name in bone_names:
        low = name.lower()
        stripped = low.split(":")[-1]
        if not (_SIDE[side].search(stripped) or stripped.startswith(side)):
            continue
        for finger in FINGERS:
            if finger in stripped and "meta" not in stripped and not stripped.endswith("_end"):
                out[finger].append(name)
    for finger in FINGERS:
        out[finger].sort(key=lambda n: [int(d) for d in re.findall(r"\d+", n.split(":")[-1])] or [0])
    return {f: b for f, b in out.items() if b}


class IKRig:
    """IK constraints and targets of one armature driven by one performer.

    ``rig`` is the ``core.retarget.RetargetRig`` the pipeline uses (rest data,
    preset, bone map). Chains the rig lacks are skipped with a warning.
    """

    def __init__(self, obj: bpy.types.Object, rig, settings: IKSettings | None = None):
        if obj is None or obj.type != "ARMATURE":
            raise RigError("IK needs an armature object")
        self.obj = obj
        self.rig = rig
        self.rest = rig.rest
        self.settings = settings or IKSettings()
        self.warnings: list[str] = []
        self.chains = self._resolve_chains()
        scale = float(self.rest.unit_scale())
        heads = self.rest.world_heads()
        self.floor_z = float(min(heads[:, 2].min(), self._world_tails()[:, 2].min()))
        self.ankle_height = self._ankle_height()
        lengths = {c.name: (c.upper, c.lower) for c in self.chains.values() if c.name != "spine"}
        self.targets = IKTargets(lengths, self.settings, scale=self._body_scale())
        self._curls_applied: dict = {}
        self.fingers = {s: finger_bones(self.rest.bone_names, s) for s in ("left", "right")}
        self.limits = limit_table(rig)
        self._unit = scale
        self.root_bone, self.lift_per_metre = self._root_lift_axis()
        self.feet = self._resolve_feet()

    # ------------------------------------------------------------ rig facts

    def _world_tails(self) -> np.ndarray:
        t = np.c_[self.rest.tails, np.ones(len(self.rest.tails))]
        return (t @ self.rest.object_matrix.T)[:, :3]

    def _resolve_chains(self) -> dict[str, ChainBones]:
        names = self.rest.bone_names
        index = {n: i for i, n in enumerate(names)}
        heads, tails = self.rest.world_heads(), self._world_tails()
        out = {}
        for cname, chain in self.rig.preset.ik_chains.items():
            tip = self.rig.bone_map.get(chain.tip, chain.tip)
            if tip not in index:
                self.warnings.append(f"IK chain {cname}: the rig has no bone {chain.tip!r}; chain skipped")
                continue
            bones = [tip]
            b = index[tip]
            for _ in range(chain.length - 1):
                b = int(self.rest.parents[b])
                if b < 0:
                    break
                bones.insert(0, names[b])
            ids = [index[n] for n in bones]
            upper = float(np.linalg.norm(heads[ids[-1]] - heads[ids[0]]))
            lower = float(np.linalg.norm(tails[ids[-1]] - heads[ids[-1]]))
            out[cname] = ChainBones(cname, bones, upper, lower)
        return out

    def _ankle_height(self) -> float:
        legs = [c for c in self.chains.values() if c.name.startswith("leg")]
        if not legs:
            return 0.08
        tails = self._world_tails()
        index = {n: i for i, n in enumerate(self.rest.bone_names)}
        return float(np.mean([tails[index[c.bones[-1]], 2] for c in legs]) - self.floor_z)

    def _body_scale(self) -> float:
        heads = self.rest.world_heads()
        return float(max(np.ptp(heads[:, 2]), 0.2) / 1.6)

    def _resolve_feet(self) -> dict[str, tuple[int, np.ndarray]]:
        """Per leg chain: the foot bone's index and its extremities relative to its head (foot frame, metres).

        The extremities are the tails of the foot and of every bone below it at rest (toes).
        """
        index = {n: i for i, n in enumerate(self.rest.bone_names)}
        out = {}
        for side, foot_name in self.rig.preset.foot_bones.items():
            chain = "leg.L" if side.lower().startswith("l") else "leg.R"
            foot = index.get(self.rig.bone_map.get(foot_name, foot_name))
            if foot is None or chain not in self.chains:
                continue
            rest = self.rest.rest_matrices[foot]
            below = [b for b in range(len(self.rest.parents)) if _descends(self.rest.parents, b, foot)]
            tails = self.rest.tails[below] - rest[:3, 3]
            out[chain] = (foot, tails @ rest[:3, :3] * self._unit)  # rest rotation is orthonormal: inverse = T
        return out

    def _root_lift_axis(self) -> tuple[str | None, np.ndarray]:
        """The root bone and the change of its ``location`` (armature units) that lifts it 1 m in world Z."""
        preset = self.rig.preset
        if not preset.root_bone:
            return None, np.zeros(3)
        name = self.rig.bone_map.get(preset.root_bone, preset.root_bone)
        if name not in self.rest.bone_names:
            return None, np.zeros(3)
        b = self.rest.bone_names.index(name)
        m = self.rest.object_matrix[:3, :3] @ self.rest.rest_matrices[b][:3, :3]
        return name, np.linalg.solve(m, np.array([0.0, 0.0, 1.0]))

    @property
    def root_index(self) -> int | None:
        return None if self.root_bone is None else self.rest.bone_names.index(self.root_bone)

    def lifted_root(self, root_location: np.ndarray | None) -> np.ndarray | None:
        """``root_location`` moved up or down as the last ``compute`` asked: planted feet decide the root height."""
        lift = float(getattr(self.targets, "root_lift", 0.0))
        if root_location is None or lift == 0.0:
            return root_location
        return np.asarray(root_location, float) + lift * self.lift_per_metre

    # ------------------------------------------------------------ set-up / removal

    def setup(self) -> list[str]:
        """Add targets, poles, constraints and IK limits; returns the chains set up."""
        if self.obj.get(STATE_KEY):
            remove_ik(self.obj)
        coll = bpy.data.collections.new(collection_name(self.obj))
        bpy.context.scene.collection.children.link(coll)
        state = {"collection": coll.name, "constraints": [], "limits": {}, "objects": []}
        pose = self.obj.pose.bones
        for cname, chain in self.chains.items():
            target = self._empty(coll, f"KR {self.obj.name} {cname} target", "SPHERE", state)
            pole = None
            if self.rig.preset.ik_chains[cname].pole_joint and len(chain.bones) >= 2:
                pole = self._empty(coll, f"KR {self.obj.name} {cname} pole", "CONE", state)
            tip = pose[chain.bones[-1]]
            con = tip.constraints.new("IK")
            con.name = f"{CONSTRAINT_NAME} {cname}"
            con.target = target
            con.chain_count = len(chain.bones)
            con.use_tail = True
            con.use_stretch = False
            con.iterations = 200
            if pole is not None:
                con.pole_target = pole
            state["constraints"].append([tip.name, con.name])
            for bone in chain.bones[-1:]:
                self._set_limits(pose[bone], state)
        for chain_name, (foot, _points) in self.feet.items():
            pb = pose[self.rest.bone_names[foot]]
            empty = self._empty(coll, f"KR {self.obj.name} {chain_name} foot", "ARROWS", state)
            empty.rotation_mode = "QUATERNION"
            con = pb.constraints.new("COPY_ROTATION")
            con.name = f"{CONSTRAINT_NAME} {chain_name} foot"
            con.target = empty
            con.target_space = con.owner_space = "WORLD"
            con.influence = 0.0
            state["constraints"].append([pb.name, con.name])
        self.obj[STATE_KEY] = json.dumps(state)
        for cname, chain in self.chains.items():
            con = pose[chain.bones[-1]].constraints[f"{CONSTRAINT_NAME} {cname}"]
            if con.pole_target is not None:
                con.pole_angle = self._calibrate_pole_angle(chain, con)
        self.place_at_rest()
        return list(self.chains)

    def _calibrate_pole_angle(self, chain: ChainBones, con) -> float:
        """The pole angle under which the IK reproduces a bent FK pose of the chain (searched, not guessed).

        The rig's bone rolls decide how Blender's pole angle relates to the bend
        plane; rather than trusting a formula, the chain is bent in FK by 60°
        about its flexion axis, the target and pole are put where that pose has
        them, and the angle whose solution best matches the FK middle joint wins.
        """
        pose = self.obj.pose.bones
        tip = pose[chain.bones[-1]]
        lim = self.limits.get(tip.name)
        saved = {n: (pose[n].rotation_mode, tuple(pose[n].rotation_quaternion)) for n in chain.bones}
        influence = con.influence
        for n in chain.bones:
            pose[n].rotation_mode = "QUATERNION"
            pose[n].rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
        if lim is not None:
            ranges = {k: (lim[1][k], lim[0][k]) for k in (0, 2)}
            axis = max(ranges, key=lambda k: max(ranges[k][0], -ranges[k][1]))
            sign = 1.0 if ranges[axis][0] >= -ranges[axis][1] else -1.0
        else:
            axis, sign = 0, 1.0
        half = np.radians(60.0) / 2 * sign
        q = [float(np.cos(half)), 0.0, 0.0, 0.0]
        q[1 + axis] = float(np.sin(half))
        tip.rotation_quaternion = q
        con.influence = 0.0
        view_layer = bpy.context.view_layer
        view_layer.update()
        mw = np.array(self.obj.matrix_world)
        world = lambda v: (mw @ np.r_[np.array(v), 1.0])[:3]
        base_head = world(pose[chain.bones[0]].head)
        mid, end = world(tip.head), world(tip.tail)
        axis_line = (end - base_head) / max(np.linalg.norm(end - base_head), 1e-9)
        bend = (mid - base_head) - np.dot(mid - base_head, axis_line) * axis_line
        bend /= max(np.linalg.norm(bend), 1e-9)
        con.target.location = end
        con.pole_target.location = mid + bend * max(chain.upper, 0.1)
        con.influence = 1.0

        def error(angle: float) -> float:
            con.pole_angle = angle
            view_layer.update()
            ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            m = np.array(ev.matrix_world)
            return float(np.linalg.norm((m @ np.r_[np.array(ev.pose.bones[tip.name].head), 1.0])[:3] - mid))

        grid = np.radians(np.arange(-180.0, 180.0, 15.0))
        best = min(grid, key=error)
        fine = best + np.radians(np.arange(-7.0, 7.5, 1.0))
        best = float(min(fine, key=error))
        con.influence = influence
        for n, (mode, quat) in saved.items():
            pose[n].rotation_quaternion = quat
            pose[n].rotation_mode = mode
        view_layer.update()
        return (best + np.pi) % (2 * np.pi) - np.pi

    def _empty(self, coll, name, shape, state) -> bpy.types.Object:
        ob = bpy.data.objects.new(name, None)
        ob.empty_display_type = shape
        ob.empty_display_size = 0.04
        coll.objects.link(ob)
        state["objects"].append(ob.name)
        return ob

    def _set_limits(self, pb: bpy.types.PoseBone, state) -> None:
        lim = self.limits.get(pb.name)
        if lim is None or pb.name in state["limits"]:
            return
        saved = {}
        for k, axis in enumerate("xyz"):
            saved[axis] = [bool(getattr(pb, f"use_ik_limit_{axis}")),
                           getattr(pb, f"ik_min_{axis}"), getattr(pb, f"ik_max_{axis}")]
            lo, hi = np.radians(lim[0][k]), np.radians(lim[1][k])
            setattr(pb, f"use_ik_limit_{axis}", True)
            setattr(pb, f"ik_min_{axis}", float(np.clip(lo, -np.pi, 0.0)))
            setattr(pb, f"ik_max_{axis}", float(np.clip(hi, 0.0, np.pi)))
        state["limits"][pb.name] = saved

    def place_at_rest(self) -> None:
        """Put every target where the rest pose has it (so a fresh set-up changes nothing)."""
        index = {n: i for i, n in enumerate(self.rest.bone_names)}
        tails = self._world_tails()
        for cname, chain in self.chains.items():
            ob = bpy.data.objects.get(f"KR {self.obj.name} {cname} target")
            if ob is not None:
                ob.location = tails[index[chain.bones[-1]]]

    # ------------------------------------------------------------ per frame

    def character_bases(self, quats: np.ndarray, root_location: np.ndarray | None) -> dict[str, np.ndarray]:
        """World positions of each chain's base (and the spine's pelvis/chest) for FK ``quats (B, 4)``."""
        return self.character_bases_many(quats[None], None if root_location is None else root_location[None])[0]

    def character_bases_many(self, quats: np.ndarray, root_location: np.ndarray | None) -> list[dict]:
        """``character_bases`` for ``quats (F, B, 4)`` at once (numpy FK, no depsgraph)."""
        root_index = None
        if self.rig.preset.root_bone:
            rb = self.rig.bone_map.get(self.rig.preset.root_bone, self.rig.preset.root_bone)
            root_index = self.rest.bone_names.index(rb) if rb in self.rest.bone_names else None
        pose = forward_kinematics(self.rest, quats, root_location, root_index)  # (F, B, 4, 4)
        om = self.rest.object_matrix
        heads = pose[..., :3, 3] @ om[:3, :3].T + om[:3, 3]
        index = {n: i for i, n in enumerate(self.rest.bone_names)}
        ylen = np.linalg.norm(self.rest.tails - self.rest.heads, axis=-1)
        tails_arm = pose[..., :3, 3] + pose[..., :3, 1] * ylen[:, None]
        tails = tails_arm @ om[:3, :3].T + om[:3, 3]
        world_rot = om[:3, :3] / self._unit  # the object's rotation without its (uniform) scale
        out = []
        for f in range(len(quats)):
            d = {}
            for cname, chain in self.chains.items():
                if cname == "spine":
                    d["pelvis"] = heads[f, index[chain.bones[0]]]
                    d["spine"] = tails[f, index[chain.bones[-1]]]
                else:
                    d[cname] = heads[f, index[chain.bones[0]]]
            for chain_name, (foot, _points) in self.feet.items():
                d[f"{chain_name} foot"] = world_rot @ pose[f, foot, :3, :3]
            out.append(d)
        return out

    def compute(self, t: float, joints: np.ndarray, states: np.ndarray, yaw_correction_deg: float,
                bases: dict, hands=None):
        """IK targets for one frame: captured ``joints (25, 3)`` world are turned into character space first."""
        pel = joints[J["SpineBase"]]
        char = joints.copy()
        if np.isfinite(pel).all() and yaw_correction_deg:
            char = rotate_about_z(joints - pel, np.radians(yaw_correction_deg)) + pel
        spine = (bases["pelvis"], bases["spine"]) if "pelvis" in bases else None
        targets = self.targets.update(t, char, states, bases, floor_z=self.floor_z, ankle_height=self.ankle_height,
                                      hands=hands, char_spine=spine)
        # Feet keep the performer's (FK) orientation in the world whatever IK does to the knee, and
        # never put a toe through the floor.
        for chain_name, (_foot, points) in self.feet.items():
            tgt = targets.get(chain_name)
            rot = bases.get(f"{chain_name} foot")
            if tgt is not None and rot is not None:
                tgt.rotation = flat_on_floor(rot, tgt.target, points, self.floor_z)
        return targets

    def apply(self, targets: dict) -> None:
        """Move the empties and set each constraint's influence; chains without a target fade out."""
        pose = self.obj.pose.bones
        for cname, chain in self.chains.items():
            con = pose[chain.bones[-1]].constraints.get(f"{CONSTRAINT_NAME} {cname}")
            if con is None:
                continue
            tgt = targets.get(cname)
            if tgt is None:
                con.influence = 0.0
                continue
            con.influence = float(np.clip(tgt.influence, 0.0, 1.0))
            con.target.location = tuple(float(v) for v in tgt.target)
            if tgt.pole is not None and con.pole_target is not None:
                con.pole_target.location = tuple(float(v) for v in tgt.pole)
        for chain_name, (foot, _points) in self.feet.items():
            con = pose[self.rest.bone_names[foot]].constraints.get(f"{CONSTRAINT_NAME} {chain_name} foot")
            tgt = targets.get(chain_name)
            if con is None:
                continue
            if tgt is None or tgt.rotation is None:
                con.influence = 0.0
                continue
            con.influence = float(np.clip(tgt.influence, 0.0, 1.0))
            con.target.rotation_quaternion = _quat_of(tgt.rotation)
        self.apply_fingers()

    def apply_fingers(self, max_angle_deg: float = 80.0) -> None:
        """Curl each finger's bones about their local X axis by the eased curl of its hand (when it changed)."""
        pose = self.obj.pose.bones
        applied = self._curls_applied
        for side, fingers in self.fingers.items():
            curl = self.targets.curl[side].value
            if side in applied and np.abs(applied[side] - curl).max() < 1e-4:
                continue
            applied[side] = curl.copy()
            for k, finger in enumerate(FINGERS):
                for name in fingers.get(finger, ()):
                    pb = pose.get(name)
                    if pb is None:
                        continue
                    a = np.radians(max_angle_deg * float(curl[k]) * (0.6 if finger == "thumb" else 1.0))
                    pb.rotation_mode = "QUATERNION"
                    pb.rotation_quaternion = (float(np.cos(a / 2)), float(np.sin(a / 2)), 0.0, 0.0)
        self._curls_applied = applied


def _quat_of(m: np.ndarray) -> tuple[float, float, float, float]:
    """w-x-y-z of one rotation matrix (3, 3), for the per-frame path (no array set-up)."""
    (a, b, c), (d, e, f), (g, h, i) = m.tolist()
    tr = a + e + i
    if tr > 0.0:
        s = 2.0 * (tr + 1.0) ** 0.5
        return 0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s
    if a > e and a > i:
        s = 2.0 * (1.0 + a - e - i) ** 0.5
        return (h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s
    if e > i:
        s = 2.0 * (1.0 + e - a - i) ** 0.5
        return (c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s
    s = 2.0 * (1.0 + i - a - e) ** 0.5
    return (d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s


def _descends(parents: np.ndarray, b: int, ancestor: int) -> bool:
    while b >= 0:
        if b == ancestor:
            return True
        b = int(parents[b])
    return False


def remove_ik(obj: bpy.types.Object) -> bool:
    """Undo ``IKRig.setup`` on ``obj``: constraints, limits, empties and collection. False if none was set up."""
    raw = obj.get(STATE_KEY)
    if not raw:
        return False
    state = json.loads(raw)
    pose = obj.pose.bones
    for bone, name in state.get("constraints", []):
        pb = pose.get(bone)
        con = None if pb is None else pb.constraints.get(name)
        if con is not None:
            pb.constraints.remove(con)
    for bone, axes in state.get("limits", {}).items():
        pb = pose.get(bone)
        if pb is None:
            continue
        for axis, (use, lo, hi) in axes.items():
            setattr(pb, f"use_ik_limit_{axis}", bool(use))
            setattr(pb, f"ik_min_{axis}", lo)
            setattr(pb, f"ik_max_{axis}", hi)
    for name in state.get("objects", []):
        ob = bpy.data.objects.get(name)
        if ob is not None:
            bpy.data.objects.remove(ob, do_unlink=True)
    coll = bpy.data.collections.get(state.get("collection", ""))
    if coll is not None:
        bpy.data.collections.remove(coll)
    del obj[STATE_KEY]
    bpy.context.view_layer.update()  # drop the removed empties from the view layer's object list now
    return True


def has_ik(obj: bpy.types.Object) -> bool:
    return bool(obj is not None and obj.get(STATE_KEY))


def local_from_pose(rest, pose_arm: np.ndarray) -> np.ndarray:
    """Local rotations ``(F, B, 4)`` whose FK gives the armature-space pose matrices ``pose_arm (F, B, 4, 4)``.

    ``basis = (parent_pose · parent_rest⁻¹ · rest)⁻¹ · pose`` per bone, rotation part only.
    """
    F, B = pose_arm.shape[:2]
    inv_rest = np.linalg.inv(rest.rest_matrices)
    out = np.empty((F, B, 4))
    for b in range(B):
        p = rest.parents[b]
        rel = rest.rest_matrices[b] if p < 0 else inv_rest[p] @ rest.rest_matrices[b]
        parent = np.broadcast_to(np.eye(4), (F, 4, 4)) if p < 0 else pose_arm[:, p]
        basis = np.linalg.inv(parent @ rel) @ pose_arm[:, b]
        out[:, b] = quat_from_matrix(basis[:, :3, :3])
    return out


def evaluated_pose(obj: bpy.types.Object, depsgraph) -> np.ndarray:
    """Armature-space pose matrices ``(B, 4, 4)`` of the evaluated object, in ``obj.pose.bones`` order."""
    ev = obj.evaluated_get(depsgraph)
    n = len(ev.pose.bones)
    m = np.empty(16 * n, dtype=np.float32)
    ev.pose.bones.foreach_get("matrix", m)
    return m.reshape(n, 4, 4).transpose(0, 2, 1).astype(np.float64)


def run_take(ik: IKRig, writer, result, *, hands=None, clamp: bool = True, progress=None):
    """Pose ``writer``'s rig frame by frame with IK on: ``(local quats (F, B, 4), root (F, 3), contacts (F, 2))``.

    ``result`` is a ``core.pipeline.TakeResult``; the FK pose is first clamped
    to the range-of-motion table (``clamp``), then the constraints refine it.
    The returned rotations (``ik.rest.bone_names`` order) and root locations
    (lifted where planted feet needed it) reproduce the constrained pose as plain FK.
    """
    obj = ik.obj
    view_layer = bpy.context.view_layer
    joints = getattr(result, "filtered_joints", None)
    states = getattr(result, "filtered_states", None)
    if joints is None:
        joints, states = result.input_joints, result.input_states
    corr = result.yaw_correction_deg if result.yaw_correction_deg is not None else np.zeros(len(result.time))
    bases = ik.character_bases_many(result.quats, result.root_location)
    order = np.array([ik.rest.bone_names.index(pb.name) for pb in obj.pose.bones])
    inverse = np.argsort(order)
    F = len(result.time)
    pose_all = np.empty((F, len(order), 4, 4))
    contacts = np.zeros((F, 2), dtype=bool)
    roots = None if result.root_location is None else np.array(result.root_location, dtype=np.float64, copy=True)
    ik.targets.reset()
    quats = clamp_rotations(result.quats, ik.rest.bone_names, ik.limits) if clamp else result.quats
    with _meshes_off(obj):
        for f in range(F):
            # The targets come from numpy FK (``bases``), not from the Blender pose: compute them first,
            # then write the pose once, with the root where the planted feet want it.
            tg = ik.compute(float(result.time[f]), joints[f], states[f], float(corr[f]), bases[f],
                            hands=None if hands is None else hands[f])
            if roots is not None:
                roots[f] = ik.lifted_root(roots[f])
            writer.write(quats[f], None if roots is None else roots[f])
            ik.apply(tg)
            contacts[f] = [bool(tg.get(c) and tg[c].locked) for c in ("leg.L", "leg.R")]
            view_layer.update()
            pose_all[f] = evaluated_pose(obj, bpy.context.evaluated_depsgraph_get())
            if progress is not None:
                progress(f, F)
    local = local_from_pose(ik.rest, pose_all[:, inverse])
    return local, roots, contacts


class _meshes_off:
    """Context manager: the armature's deformed meshes are not evaluated while a take is baked.

    Their Armature modifiers are switched off in the viewport (the pose does not
    depend on them) and switched back afterwards, even on error.
    """

    def __init__(self, obj):
        self.mods = [m for o in bpy.data.objects if o.type == "MESH" for m in o.modifiers
                     if m.type == "ARMATURE" and m.object == obj and m.show_viewport]

    def __enter__(self):
        for m in self.mods:
            m.show_viewport = False
        return self

    def __exit__(self, *exc):
        for m in self.mods:
            m.show_viewport = True


__all__ = ["IKRig", "remove_ik", "has_ik", "run_take", "local_from_pose", "finger_bones", "CHAINS"]
