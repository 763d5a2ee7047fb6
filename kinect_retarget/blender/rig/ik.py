"""Blender IK on the five chains (docs/DESIGN.md#ik): set-up, per-frame targets, removal that leaves the rig as it was.

``IKRig.setup()`` adds, for every IK chain of the preset, an empty target (and
pole) in a collection of the add-on's own and a ``KinematicConstraint`` on the
chain's tip bone, and applies the preset's range-of-motion table as Blender's
per-bone IK limits. Everything it changes on the user's rig is remembered on
the armature object (``KR_IK_STATE``) so ``remove()`` — also after a reload —
puts every limit back, deletes the constraints, the empties and the
collection, and leaves no trace. ``apply()`` places the targets that
``core.ik.IKTargets`` computed and curls the fingers.

``run_take()`` runs a whole retargeted take through the constraints and
returns the visual result as plain FK rotations (for export): the targets of
the whole take first (``IKRig.compute_take``, vectorised where no state is
involved), then ``BATCH_FRAMES`` frames per depsgraph update, each on a
temporary copy of the rig (``_EvaluationCopies``), with the same keys as the
frame-by-frame reference ``run_take_frames()``.

On a rig whose limb tails are not its joints (glTF imports: bones of invented
length), live capture and ``run_take_frames`` pose those limbs with
``IKRig.solve_limbs`` (numpy, onto the joint) instead of the constraint, which
would aim the far-away tail (docs/DESIGN.md#ik).
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from dataclasses import dataclass
from functools import lru_cache

import bpy
import _bpy  # after bpy, which creates it: operator calls without bpy.ops' view-layer updates (``_mode_set``)
import numpy as np

from ...core.ik import CHAINS, FINGERS, IKSettings, IKTargets, flat_on_floor, flat_on_floor_many, performer_lengths
from ...core.limits import clamp_rotations, limit_table
from ...core.rig import RestData
from ...core.quat import any_perpendicular, matrix_from_quat, quat_between, quat_from_matrix, rotate_about_z
from ...core.retarget import forward_kinematics
from ...core.skeleton import J
from ...core.steps import drain
from ...errors import RigError

_BONE_KEY_PROPS = (("use_connect", bool, 1), ("use_inherit_rotation", bool, 1), ("head_local", np.float32, 3),
                   ("tail_local", np.float32, 3), ("matrix_local", np.float32, 16))
_POSE_KEY_PROPS = tuple((f"{a}_{x}", dtype, 1) for a, dtype in (("lock_ik", bool), ("use_ik_limit", bool),
                        ("ik_min", np.float32), ("ik_max", np.float32), ("ik_stiffness", np.float32))
                        for x in "xyz") + (("ik_stretch", np.float32, 1), ("matrix_basis", np.float32, 16),
                                           ("rotation_quaternion", np.float32, 4), ("rotation_euler", np.float32, 3),
                                           ("rotation_axis_angle", np.float32, 4))
"""What ``IKRig._setup_key`` reads of every bone and pose bone in bulk: (property, dtype, values per item)."""


def _pole_angle(best: float) -> float:
    """The pole angle the search found, ``best``, in [-π, π)."""
    return (best + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class _PoleFound:
    """What the pole-angle search of one chain found: the ``angle`` (radians) and where it left the IK
    ``target`` and the ``pole`` (the empties' locations, Blender's own floats)."""

    angle: float
    target: tuple[float, float, float]
    pole: tuple[float, float, float]


CONSTRAINT_NAME = "KR IK"
STATE_KEY = "KR_IK_STATE"
# What ``IKRig.setup``'s pole-angle search found, by everything it depends on (``IKRig._setup_key``): per
# chain the angle and where the search left the target and the pole. A process that bakes the same rig many
# times (a batch worker) searches once per rig state.
_POLE_ANGLES: dict[str, dict[str, "_PoleFound"]] = {}
# The pole-angle search's angles (radians): a coarse grid 15° apart, then 1° steps around its best.
_POLE_GRID = np.radians(np.arange(-180.0, 180.0, 15.0))
_POLE_FINE = np.radians(np.arange(-7.0, 7.5, 1.0))
_RIG_FACT_NAMES = ("warnings", "chains", "floor_z", "ankle_height", "fingers", "anatomy", "limits", "root_bone",
                   "lift_per_metre", "feet", "foot_floors")
# ``IKRig._rig_facts`` by the digest of what the rig was bound from (``IKRig``'s ``rig_key``).
_RIG_FACTS: dict[str, dict] = {}
_SIDE = {"left": re.compile(r"(^|[^a-z])(left|l)([^a-z]|$)|\.l$|_l$", re.I),
         "right": re.compile(r"(^|[^a-z])(right|r)([^a-z]|$)|\.r$|_r$", re.I)}


HINGE_SIDE_DEG = 10.0
"""A chain tip whose side swing the range-of-motion table keeps within ± this (knees, elbows: 10°) is a hinge."""


def hinge_side_axis(limits) -> int | None:
    """The local axis (0 = X, 2 = Z) a hinge's IK locks, from its ``(min (3,), max (3,))`` limits in degrees:
    the swing axis other than the flexion one (the larger range), when its range is at most
    ±``HINGE_SIDE_DEG``; None for a ball joint.

    Blender's IK treats a knee as a ball joint and, from a captured knee that bends a little sideways
    (Kinect v2 reads straight legs bow-legged), keeps bending it about the side axis into the limit
    instead of flexing it: measured on Labanotation Ges02, the ankle stopped 3 cm short of its target,
    under the floor. Locked, the knee flexes in the plane of its pole, as the pole says.
    """
    lo, hi = np.asarray(limits[0], dtype=np.float64), np.asarray(limits[1], dtype=np.float64)
    span = {k: hi[k] - lo[k] for k in (0, 2)}
    flexion = max(span, key=span.get)
    side = 2 - flexion
    return side if span[side] <= 2.0 * HINGE_SIDE_DEG + 1e-6 < span[flexion] else None


PREBEND_DEG = 2.0
"""Least flexion of a hinge under IK (and in the FK pose IK starts from): Blender's IK bends a straight
joint whichever way the start pose leans, and a knee starting at its 5° extension kept extending into the
limit, 1 cm short of its target (Labanotation Ges01). Two degrees shorten a leg by 0.02 %."""


def prebent(table: dict) -> dict:
    """The range-of-motion ``table`` with every hinge (``hinge_side_axis``) flexed at least ``PREBEND_DEG``."""
    out = {}
    for name, (lo, hi) in table.items():
        lo, hi = np.array(lo, dtype=np.float64), np.array(hi, dtype=np.float64)
        side = hinge_side_axis((lo, hi))
        if side is not None:
            flex = 2 - side
            if -lo[flex] >= hi[flex]:  # flexion is the negative rotation
                hi[flex] = min(hi[flex], -PREBEND_DEG)
            else:
                lo[flex] = max(lo[flex], PREBEND_DEG)
        out[name] = (lo, hi)
    return out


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

    def __init__(self, obj: bpy.types.Object, rig, settings: IKSettings | None = None, *,
                 calibration: dict | None = None, rig_key: str | None = None):
        """``rig_key``: a digest of everything ``rig`` was bound from (``headless.binding_key``); the facts
        ``_rig_facts`` works out of the rig alone are then worked out once per key (a batch worker binds the
        same rig take after take), and every IKRig gets its own copy of them."""
        if obj is None or obj.type != "ARMATURE":
            raise RigError("IK needs an armature object")
        self.obj = obj
        self.rig = rig
        self.rest = rig.rest
        self.settings = settings or IKSettings()
        self._unit = float(self.rest.unit_scale())
        facts = _RIG_FACTS.get(rig_key) if rig_key is not None else None
        if facts is None:
            facts = self._rig_facts()
            if rig_key is not None:
                if len(_RIG_FACTS) >= 8:
                    _RIG_FACTS.clear()
                _RIG_FACTS[rig_key] = copy.deepcopy(facts)
        else:
            for name, value in copy.deepcopy(facts).items():
                setattr(self, name, value)
        lengths = {c.name: (c.upper, c.lower) for c in self.chains.values() if c.name != "spine"}
        calibration = calibration or {}
        sigma = self._body_scale(calibration.get("performer_hip_height"))
        self.targets = IKTargets(lengths, self.settings, scale=sigma, performer_lengths=performer_lengths(calibration))
        self._curls_applied: dict = {}
        self._base_rest_cache = None
        self.effectors = self.effectors_for(obj.data)
        # Limbs whose tip's tail is not their joint (``effectors``): ``solve_limbs`` poses them, not Blender's IK.
        self.analytic = [c for c in self.effectors if c != "spine" and len(self.chains[c].bones) == 2
                         and self.rig.preset.ik_chains[c].pole_joint]
        self._solved: set[str] = set()

    # ------------------------------------------------------------ rig facts

    def _rig_facts(self) -> dict:
        """What ``__init__`` works out of ``self.rig`` alone, by attribute name (also set on ``self``)."""
        rig = self.rig
        self.warnings: list[str] = []
        self.chains = self._resolve_chains()
        self.floor_z = self.rest.floor_z([rig.bone_map.get(b, b) for b in rig.preset.foot_bones.values()])
        self.ankle_height = self._ankle_height()
        self.fingers = {s: finger_bones(self.rest.bone_names, s) for s in ("left", "right")}
        self.anatomy = limit_table(rig)  # the range of motion IK keeps (docs/DESIGN.md#ik)
        self.limits = prebent(self.anatomy)  # ...with the hinges' least flexion IK starts from
        self.root_bone, self.lift_per_metre = self._root_lift_axis()
        self.feet = self._resolve_feet()  # and ``foot_floors``
        return {name: getattr(self, name) for name in _RIG_FACT_NAMES}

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

    def _body_scale(self, performer_hip_height: float | None = None) -> float:
        """σ for the torso volume: character hip height / the performer's calibrated hip height (T-pose),
        else character height / 1.6 m."""
        heads = self.rest.world_heads()
        pelvis = self.chains.get("spine")
        if performer_hip_height and performer_hip_height > 0.2 and pelvis is not None:
            hip = heads[self.rest.bone_names.index(pelvis.bones[0]), 2] - self.floor_z
            if hip > 0.0:
                return float(hip / performer_hip_height)
        return float(max(np.ptp(heads[:, 2]), 0.2) / 1.6)

    def _resolve_feet(self) -> dict[str, tuple[int, np.ndarray]]:
        """Per leg chain: the foot bone's index and its extremities relative to its head (foot frame, metres).

        The extremities are the heads of the bones below the foot (toe joints) and the tails of the foot and
        of every bone below it at rest (toe ends); ``foot_floors`` says how low each may go.
        """
        index = {n: i for i, n in enumerate(self.rest.bone_names)}
        out = {}
        self.foot_floors: dict[str, np.ndarray] = {}
        feet = self.rest.below([self.rig.bone_map.get(b, b) for b in self.rig.preset.foot_bones.values()])
        lowest_head = float(self.rest.world_heads()[feet, 2].min()) if feet else self.floor_z
        for side, foot_name in self.rig.preset.foot_bones.items():
            chain = "leg.L" if side.lower().startswith("l") else "leg.R"
            foot = index.get(self.rig.bone_map.get(foot_name, foot_name))
            if foot is None or chain not in self.chains:
                continue
            rest = self.rest.rest_matrices[foot]
            below = [b for b in range(len(self.rest.parents)) if _descends(self.rest.parents, b, foot)]
            joints = [b for b in below if b != foot]
            points = np.vstack([self.rest.heads[joints], self.rest.tails[below]]) - rest[:3, 3]
            out[chain] = (foot, points @ rest[:3, :3] * self._unit)  # rest rotation is orthonormal: inverse = T
            # A toe joint no lower than the lowest foot joint at rest (what stands on the floor), a tail no
            # lower than the floor (the lowest head or tail): pitching only to the tails let the toe-end
            # joint go 1 cm under where it stands at rest.
            self.foot_floors[chain] = np.r_[np.full(len(joints), max(lowest_head, self.floor_z)),
                                            np.full(len(below), self.floor_z)]
        return out

    def effectors_for(self, data: bpy.types.Armature) -> dict[str, tuple[float, float]]:
        """Chains whose tip bone's Blender tail is not at the joint the target stands for (glTF imports
        give bones invented lengths: a shin 42 m long, its tail far past the ankle): per chain
        ``(joint distance, tail distance)`` in world metres from the bone the tail's offset is measured
        from (the tip's head for a limb, the chain base for the spine). Blender's IK puts the *tail* on
        its target, so ``effector_targets`` moves the target along the solved tip bone to where the
        tail must go for the joint to land on the captured one."""
        out = {}
        bones = data.bones
        scale = float(self.rest.unit_scale())
        for cname, chain in self.chains.items():
            tip = chain.bones[-1]
            lead = self.rig.lead_bone_name(tip) if tip in self.rig.mapped_names else None
            if lead is None or tip not in bones:
                continue
            tail = np.array(bones[tip].tail_local, dtype=np.float64)
            joint = self.rest.heads[self.rest.index(lead)]
            start = self.rest.heads[self.rest.index(tip if cname != "spine" else chain.bones[0])]
            joint_d = float(np.linalg.norm(joint - start)) * scale
            tail_d = float(np.linalg.norm(tail - start)) * scale
            if np.linalg.norm(tail - joint) * scale > 1e-4 and joint_d > 1e-6:
                out[cname] = (joint_d, tail_d)
        return out

    def effector_targets(self, cname: str, target: np.ndarray, pole: np.ndarray | None, base: np.ndarray,
                         effectors: dict | None = None) -> np.ndarray:
        """Where the tail of chain ``cname``'s tip bone must go so its joint reaches ``target (F, 3)``.

        ``base (F, 3)`` is the chain's base (hip, shoulder or pelvis) in world metres as the frame has
        it, ``pole (F, 3)`` the pole target. The identity for chains whose tail is the joint. A limb's
        knee (elbow) is solved in the plane of base, target and pole (the plane Blender's pole makes),
        and the tail put on the tip bone's line through it; the spine is stretched from its base.
        """
        target = np.asarray(target, dtype=np.float64)
        effectors = self.effectors if effectors is None else effectors
        if cname not in effectors:
            return target
        joint_d, tail_d = effectors[cname]
        base = np.broadcast_to(np.asarray(base, dtype=np.float64), target.shape)
        reach = target - base
        dist = np.linalg.norm(reach, axis=-1, keepdims=True)
        u = reach / np.where(dist > 1e-9, dist, 1.0)
        if cname == "spine" or pole is None:
            return base + u * (dist * tail_d / joint_d)
        upper = self.chains[cname].upper
        d = np.clip(dist, abs(upper - joint_d) + 1e-6, upper + joint_d - 1e-6)
        side = np.asarray(pole, dtype=np.float64) - base
        side = side - (side * u).sum(-1, keepdims=True) * u
        n = np.linalg.norm(side, axis=-1, keepdims=True)
        side = np.where(n > 1e-9, side / np.where(n > 1e-9, n, 1.0), any_perpendicular(u))
        cos_a = np.clip((upper ** 2 + d ** 2 - joint_d ** 2) / (2 * upper * d), -1.0, 1.0)
        knee = base + upper * (cos_a * u + np.sqrt(1.0 - cos_a ** 2) * side)
        shin = base + u * d - knee
        shin /= np.maximum(np.linalg.norm(shin, axis=-1, keepdims=True), 1e-9)
        return knee + shin * tail_d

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
        key = self._setup_key()
        known = _POLE_ANGLES.get(key, {})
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
        found = {}
        poled = [(cname, chain, con) for cname, chain in self.chains.items()
                 if (con := pose[chain.bones[-1]].constraints[f"{CONSTRAINT_NAME} {cname}"]).pole_target is not None]
        with meshes_off(self.obj):  # the search reads bones only: no mesh is deformed per angle tried
            if not known and self._searchable_together([chain for _, chain, _ in poled]):
                found = self._calibrate_pole_angles(poled)
                for cname, _, con in poled:
                    con.pole_angle = found[cname].angle
            else:
                for cname, chain, con in poled:
                    found[cname] = self._calibrate_pole_angle(chain, con, known=known.get(cname))
                    con.pole_angle = found[cname].angle
        _POLE_ANGLES[key] = found
        self.place_at_rest()
        return list(self.chains)

    def _setup_key(self) -> str:
        """A digest of everything ``setup``'s pole-angle search reads: the armature's bones, the object's
        matrix, every pose bone's transform, IK settings and constraints, the chains and their limits."""
        h = hashlib.sha256()
        h.update(np.array(self.obj.matrix_world, dtype=np.float64).tobytes())
        bones, pose = self.obj.data.bones, self.obj.pose.bones
        # Bulk reads (``foreach_get``) for what every bone has; a loop only for names, enums and constraints.
        for coll, props in ((bones, _BONE_KEY_PROPS), (pose, _POSE_KEY_PROPS)):
            for prop, dtype, width in props:
                values = np.empty(len(coll) * width, dtype=dtype)
                coll.foreach_get(prop, values)
                h.update(prop.encode() + values.tobytes())
        h.update(repr([(b.name, b.parent.name if b.parent else "", b.inherit_scale) for b in bones]).encode())
        h.update(repr([(pb.name, pb.rotation_mode) for pb in pose]).encode())
        h.update(repr([(pb.name, c.type, c.name, c.influence, c.mute, getattr(c, "target", None),
                        getattr(c, "subtarget", "")) for pb in pose for c in pb.constraints]).encode())
        h.update(self.obj.pose.ik_solver.encode())
        h.update(repr(sorted((c.name, c.bones, c.upper, c.lower) for c in self.chains.values())).encode())
        h.update(repr(sorted((k, np.asarray(v).tolist()) for k, v in self.limits.items())).encode())
        return h.hexdigest()

    def _calibrate_pole_angle(self, chain: ChainBones, con, known: "_PoleFound | None" = None) -> "_PoleFound":
        """The pole angle under which the IK reproduces a bent FK pose of the chain (searched, not guessed).

        The rig's bone rolls decide how Blender's pole angle relates to the bend
        plane; rather than trusting a formula, the chain is bent in FK by 60°
        about its flexion axis, the target and pole are put where that pose has
        them, and the angle whose solution best matches the FK middle joint wins.
        Returns the angle and where the target and pole were left.
        ``known``: what an earlier search from this very state found. When the chain's bones are in
        quaternion mode and the armature uses Blender's stateless (legacy) IK solver, the search leaves
        the data as it found it but for the target, the pole and the angle, so those are set and nothing
        is evaluated (the next depsgraph update evaluates the same data); otherwise every step but the
        search itself runs, so the scene ends as it would.
        """
        pose = self.obj.pose.bones
        if known is not None and self.obj.pose.ik_solver == "LEGACY" and all(
                pose[n].rotation_mode == "QUATERNION" for n in chain.bones):
            con.target.location = known.target
            con.pole_target.location = known.pole
            con.pole_angle = known.angle
            return known
        view_layer = bpy.context.view_layer
        saved = self._bend(chain, con)
        view_layer.update()
        mid = self._aim(chain, con)

        def error(angle: float) -> float:
            con.pole_angle = angle
            view_layer.update()
            ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            return self._tip_error(chain, mid, np.array(ev.matrix_world), ev.pose.bones)

        if known is None:
            best = min(_POLE_GRID, key=error)
            best = float(min(best + _POLE_FINE, key=error))
        else:
            error(known.angle)  # the scene as the search leaves it: the last angle tried, evaluated
            best = known.angle
        self._unbend(chain, con, saved)
        view_layer.update()
        angle = best if known is not None else _pole_angle(best)
        return _PoleFound(angle, tuple(con.target.location), tuple(con.pole_target.location))

    def _searchable_together(self, poled: list[ChainBones]) -> bool:
        """Whether the pole chains ``poled`` can be searched at once (``_calibrate_pole_angles``): each angle's
        solution of one chain must then not depend on what the others are doing. So Blender's legacy solver
        (it solves each chain's own bone tree), no bone in two chains, no pole chain's bone above a bone of
        another chain, and nothing else that could couple them: no constraint but ours on any bone, no
        driver on the armature. Otherwise the chains are searched one at a time, as before."""
        if self.obj.pose.ik_solver != "LEGACY" or len(poled) < 2:
            return False
        if any(ad is not None and len(ad.drivers) for ad in (self.obj.animation_data, self.obj.data.animation_data)):
            return False
        if any(not c.name.startswith(CONSTRAINT_NAME) for pb in self.obj.pose.bones for c in pb.constraints):
            return False
        bones = self.obj.data.bones
        owner: dict[str, str] = {}
        for chain in self.chains.values():
            for name in chain.bones:
                if owner.setdefault(name, chain.name) != chain.name:
                    return False
        for chain in poled:
            for name in chain.bones:
                for below in bones[name].children_recursive:
                    if owner.get(below.name, chain.name) != chain.name:
                        return False
        return True

    def _calibrate_pole_angles(self, poled: list) -> dict[str, "_PoleFound"]:
        """``_calibrate_pole_angle`` of every chain of ``poled`` ((name, chain, constraint) triples) at once:
        all bent, aimed and tried in the same depsgraph updates, 39 for any number of chains. Only for chains
        that ``_searchable_together`` allows; each finds the angle and leaves the target and pole it would alone
        (tests/blender/test_ik.py compares the two paths)."""
        view_layer = bpy.context.view_layer
        saved = {cname: self._bend(chain, con) for cname, chain, con in poled}
        view_layer.update()
        mids = {cname: self._aim(chain, con) for cname, chain, con in poled}

        def errors(angles: dict[str, float]) -> dict[str, float]:
            for cname, _, con in poled:
                con.pole_angle = angles[cname]
            view_layer.update()
            ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
            m, bones = np.array(ev.matrix_world), ev.pose.bones
            return {cname: self._tip_error(chain, mids[cname], m, bones) for cname, chain, _ in poled}

        def best_of(tries: dict[str, np.ndarray]) -> dict:
            # ``min`` over each chain's own errors in order: the first of equal errors, as the one-chain search
            tried = [errors({cname: tries[cname][i] for cname, _, _ in poled}) for i in range(len(tries[poled[0][0]]))]
            return {cname: tries[cname][min(range(len(tried)), key=lambda i: tried[i][cname])] for cname, _, _ in poled}

        best = best_of({cname: _POLE_GRID for cname, _, _ in poled})
        best = best_of({cname: best[cname] + _POLE_FINE for cname, _, _ in poled})
        for cname, chain, con in poled:
            self._unbend(chain, con, saved[cname])
        view_layer.update()
        return {cname: _PoleFound(_pole_angle(float(best[cname])), tuple(con.target.location),
                                  tuple(con.pole_target.location)) for cname, _, con in poled}

    def _bend(self, chain: ChainBones, con) -> tuple:
        """The pole search's FK pose: the chain straight, its tip bent 60° about its flexion axis, the
        constraint off. Returns what ``_unbend`` puts back."""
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
        return saved, influence

    def _aim(self, chain: ChainBones, con) -> np.ndarray:
        """After ``_bend`` and an update: the target and pole where the bent pose has them, the constraint on.
        Returns the bent middle joint (world), which the IK solution should reproduce."""
        pose = self.obj.pose.bones
        tip = pose[chain.bones[-1]]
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
        return mid

    @staticmethod
    def _tip_error(chain: ChainBones, mid: np.ndarray, m: np.ndarray, bones) -> float:
        """How far the evaluated pose ``bones`` under world matrix ``m`` has the chain's middle joint from the
        bent pose's ``mid``."""
        x, y, z = bones[chain.bones[-1]].head
        return float(np.linalg.norm((m @ np.array((x, y, z, 1.0)))[:3] - mid))

    def _unbend(self, chain: ChainBones, con, saved: tuple) -> None:
        """Undo ``_bend``: the constraint's influence and the chain's rotations as they were."""
        pose = self.obj.pose.bones
        rotations, influence = saved
        con.influence = influence
        for n, (mode, quat) in rotations.items():
            pose[n].rotation_quaternion = quat
            pose[n].rotation_mode = mode

    def _empty(self, coll, name, shape, state) -> bpy.types.Object:
        ob = bpy.data.objects.new(name, None)
        ob.empty_display_type = shape
        ob.empty_display_size = 0.04
        coll.objects.link(ob)
        state["objects"].append(ob.name)
        return ob

    def _set_limits(self, pb: bpy.types.PoseBone, state) -> None:
        """The range-of-motion table as Blender's IK limits on ``pb``; a hinge (``hinge_side_axis``) also gets
        its side axis locked (docs/DESIGN.md#ik). What it changes is saved in ``state`` for ``remove_ik``."""
        lim = self.limits.get(pb.name)
        if lim is None or pb.name in state["limits"]:
            return
        saved = {}
        side = hinge_side_axis(lim)
        for k, axis in enumerate("xyz"):
            saved[axis] = [bool(getattr(pb, f"use_ik_limit_{axis}")),
                           getattr(pb, f"ik_min_{axis}"), getattr(pb, f"ik_max_{axis}"),
                           bool(getattr(pb, f"lock_ik_{axis}"))]
            lo, hi = np.radians(lim[0][k]), np.radians(lim[1][k])
            setattr(pb, f"use_ik_limit_{axis}", True)
            setattr(pb, f"ik_min_{axis}", float(np.clip(lo, -np.pi, 0.0)))
            setattr(pb, f"ik_max_{axis}", float(np.clip(hi, 0.0, np.pi)))
            if k == side:
                setattr(pb, f"lock_ik_{axis}", True)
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
        """``character_bases`` for ``quats (F, B, 4)`` at once (numpy FK, no depsgraph): one dict per frame."""
        arrays = self.character_bases_arrays(quats, root_location)
        return [{k: v[f] for k, v in arrays.items()} for f in range(len(quats))]

    def character_bases_arrays(self, quats: np.ndarray, root_location: np.ndarray | None) -> dict[str, np.ndarray]:
        """The chain bases of ``quats (F, B, 4)`` as arrays: ``{chain: (F, 3)}``, ``"pelvis"``/``"spine"`` (F, 3)
        world metres, ``"<leg> foot"`` the foot's world rotation ``(F, 3, 3)``."""
        rest, bones, root_index = self._base_rest()
        local = np.asarray(quats)[..., bones, :]
        pose = forward_kinematics(rest, local, root_location, root_index)  # (F, b, 4, 4), only these bones
        om = self.rest.object_matrix
        index = {n: i for i, n in enumerate(rest.bone_names)}
        ylen = np.linalg.norm(rest.tails - rest.heads, axis=-1)
        world_rot = om[:3, :3] / self._unit  # the object's rotation without its (uniform) scale

        def head(name: str) -> np.ndarray:
            return pose[:, index[name], :3, 3] @ om[:3, :3].T + om[:3, 3]

        out: dict[str, np.ndarray] = {}
        for cname, chain in self.chains.items():
            if cname == "spine":
                out["pelvis"] = head(chain.bones[0])
                b = index[chain.bones[-1]]
                out["spine"] = (pose[:, b, :3, 3] + pose[:, b, :3, 1] * ylen[b]) @ om[:3, :3].T + om[:3, 3]
            else:
                out[cname] = head(chain.bones[0])
        for chain_name, (foot, _points) in self.feet.items():
            out[f"{chain_name} foot"] = world_rot @ pose[:, index[self.rest.bone_names[foot]], :3, :3]
        return out

    def _base_rest(self):
        """``(rest data of just the bones the chain bases need, their indices in the rig, the root's index
        there or None)``: FK of those bones alone gives their pose exactly as FK of the whole rig does."""
        if self._base_rest_cache is not None:
            return self._base_rest_cache
        names = self.rest.bone_names
        wanted = [names.index(c.bones[0]) for c in self.chains.values()]
        wanted += [names.index(self.chains["spine"].bones[-1])] if "spine" in self.chains else []
        wanted += [foot for foot, _points in self.feet.values()]
        root_index = None
        if self.rig.preset.root_bone:
            rb = self.rig.bone_map.get(self.rig.preset.root_bone, self.rig.preset.root_bone)
            root_index = names.index(rb) if rb in names else None
            wanted += [] if root_index is None else [root_index]
        keep: set[int] = set()
        for b in wanted:
            while b >= 0 and b not in keep:
                keep.add(b)
                b = int(self.rest.parents[b])
        bones = np.array(sorted(keep), dtype=np.intp)  # hierarchy order is kept: parents before children
        position = {int(b): k for k, b in enumerate(bones)}
        parents = [position.get(int(self.rest.parents[b]), -1) for b in bones]
        rest = RestData([names[b] for b in bones], parents, self.rest.rest_matrices[bones], self.rest.tails[bones],
                        self.rest.object_matrix, self.rest.name)
        self._base_rest_cache = (rest, bones, None if root_index is None else position[root_index])
        return self._base_rest_cache

    def compute(self, t: float, joints: np.ndarray, states: np.ndarray, yaw_correction_deg: float,
                bases: dict, hands=None):
        """IK targets for one frame: captured ``joints (25, 3)`` world are turned into character space first."""
        self._solved = set()  # until ``solve_limbs`` poses this frame's limbs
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
                tgt.rotation = flat_on_floor(rot, tgt.target, points, self.foot_floors[chain_name])
        return targets

    def compute_take(self, times: np.ndarray, joints: np.ndarray, states: np.ndarray, yaw_correction_deg: np.ndarray,
                     bases: dict, hands: np.ndarray | None = None):
        """``compute`` for a whole take at once: ``joints (F, 25, 3)`` world, ``states (F, 25)``, ``yaw_correction_deg
        (F,)``, ``bases`` from ``character_bases_arrays``, ``hands (F, 2)`` or None.

        Returns ``(targets: F dicts as compute gives, root_lift (F,) metres, curls (F, 2, 5))``; the
        stateless steps run vectorised over the frames (``IKTargets.update_take``).
        """
        self._solved = set()
        joints = np.asarray(joints, dtype=np.float64)
        yaw = np.asarray(yaw_correction_deg, dtype=np.float64)
        pel = joints[:, J["SpineBase"]]
        turn = np.isfinite(pel).all(-1) & (yaw != 0.0)
        char = joints.copy()
        if turn.any():
            p = pel[turn][:, None]
            char[turn] = rotate_about_z(joints[turn] - p, np.radians(yaw[turn])[:, None]) + p
        spine = (bases["pelvis"], bases["spine"]) if "pelvis" in bases else None
        targets, lifts, curls = self.targets.update_take(times, char, states, bases, floor_z=self.floor_z,
                                                         ankle_height=self.ankle_height, hands=hands, char_spine=spine)
        for chain_name, (_foot, points) in self.feet.items():
            rot = bases.get(f"{chain_name} foot")
            frames = [f for f, tg in enumerate(targets) if tg.get(chain_name) is not None]
            if rot is None or not frames:
                continue
            ankles = np.array([targets[f][chain_name].target for f in frames])
            flat = flat_on_floor_many(rot[frames], ankles, points, self.foot_floors[chain_name])
            for k, f in enumerate(frames):
                targets[f][chain_name].rotation = flat[k]
        return targets, lifts, curls

    def effectors_of(self, cname: str, tgt, bases: dict, lift: float | None = None,
                     effectors: dict | None = None) -> np.ndarray:
        """``effector_targets`` of one frame's ``ChainTarget`` with that frame's ``bases``, which rise with
        the root lift (``lift`` metres, default: the one the last ``compute`` asked)."""
        base = np.asarray(bases["pelvis"] if cname == "spine" else bases[cname], dtype=np.float64)
        base = base + np.array([0.0, 0.0, float(self.targets.root_lift if lift is None else lift)])
        return self.effector_targets(cname, np.asarray(tgt.target, dtype=np.float64)[None],
                                     None if tgt.pole is None else np.asarray(tgt.pole, dtype=np.float64)[None],
                                     base[None], effectors)[0]

    def apply(self, targets: dict, bases: dict | None = None) -> None:
        """Move the empties and set each constraint's influence; chains without a target fade out.
        ``bases`` (the frame's ``character_bases``) lets chains whose tail is not their joint aim right."""
        pose = self.obj.pose.bones
        for cname, chain in self.chains.items():
            con = pose[chain.bones[-1]].constraints.get(f"{CONSTRAINT_NAME} {cname}")
            if con is None:
                continue
            tgt = targets.get(cname)
            if tgt is None:
                con.influence = 0.0
                continue
            con.influence = 0.0 if cname in self._solved else float(np.clip(tgt.influence, 0.0, 1.0))
            effector = tgt.target
            if cname in self.effectors and bases is not None:
                effector = self.effectors_of(cname, tgt, bases)
            con.target.location = tuple(float(v) for v in effector)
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

    def solve_limbs(self, quats: np.ndarray, root_location: np.ndarray | None, targets: dict) -> np.ndarray:
        """The FK pose ``quats (B, 4)`` with each ``analytic`` limb solved onto its target in numpy, for the
        frame's root (the lifted one that is written); ``apply`` then leaves those chains' constraints off.

        A glTF import gives bones invented lengths: the shin's tail sits 42 m past the ankle. Blender's IK
        moves that tail and stops within its angle tolerance, which leaves the ankle 20 cm or more off and
        its knee where the FK had it (the thigh barely moves a tail so far away). Here the knee is put in
        the plane of hip, target and pole at the bones' own lengths (as ``effector_targets`` does), the
        thigh and then the shin swung onto it by the least rotation, and ``influence`` blends from the FK
        pose, as a constraint's does. The rig's bone data is never touched.
        """
        self._solved = set()
        chains = [c for c in self.analytic if targets.get(c) is not None and targets[c].influence > 0.0]
        if not chains:
            return quats
        quats = np.array(quats, dtype=np.float64, copy=True)
        root = None if root_location is None else np.asarray(root_location, dtype=np.float64)[None]
        pose = forward_kinematics(self.rest, quats[None], root, self.root_index)[0]
        om = self.rest.object_matrix
        turn = om[:3, :3] / self._unit  # world rotation of armature space (uniform scale taken out)
        index = self.rest.index
        for cname in chains:
            chain, tgt = self.chains[cname], targets[cname]
            bones = [index(chain.bones[0]), index(chain.bones[1]), index(self.rig.lead_bone_name(chain.bones[1]))]
            hip, knee0, ankle0 = (pose[b, :3, 3] @ om[:3, :3].T + om[:3, 3] for b in bones)
            upper, lower = np.linalg.norm(knee0 - hip), np.linalg.norm(ankle0 - knee0)
            reach = np.asarray(tgt.target, dtype=np.float64) - hip
            dist = float(np.linalg.norm(reach))
            if upper < 1e-6 or lower < 1e-6 or dist < 1e-9:
                continue
            u = reach / dist
            d = float(np.clip(dist, abs(upper - lower) + 1e-6, upper + lower - 1e-6))
            side = (knee0 - hip) if tgt.pole is None else np.asarray(tgt.pole, dtype=np.float64) - hip
            side = side - np.dot(side, u) * u
            n = np.linalg.norm(side)
            side = side / n if n > 1e-9 else any_perpendicular(u)
            cos_a = float(np.clip((upper ** 2 + d ** 2 - lower ** 2) / (2 * upper * d), -1.0, 1.0))
            knee = hip + upper * (cos_a * u + np.sqrt(1.0 - cos_a ** 2) * side)
            swing_thigh = matrix_from_quat(quat_between(_unit(knee0 - hip), _unit(knee - hip)))
            ankle1 = hip + swing_thigh @ (ankle0 - hip)
            swing_shin = matrix_from_quat(quat_between(_unit(ankle1 - knee), _unit(hip + u * d - knee)))
            solved = pose.copy()
            for b, swing in ((bones[0], swing_thigh), (bones[1], swing_shin @ swing_thigh)):
                solved[b, :3, :3] = turn.T @ swing @ turn @ pose[b, :3, :3]
            local = local_from_pose(self.rest, solved[None], bones=np.array(bones[:2]))[0]
            w = float(np.clip(tgt.influence, 0.0, 1.0))
            for k, b in enumerate(bones[:2]):
                q = local[k] * (1.0 if np.dot(local[k], quats[b]) >= 0 else -1.0)
                q = quats[b] * (1.0 - w) + q * w
                quats[b] = q / np.linalg.norm(q)
            self._solved.add(cname)
        return quats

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
                    pb.rotation_mode = "QUATERNION"
                    pb.rotation_quaternion = finger_rotation(finger, float(curl[k]), max_angle_deg)
        self._curls_applied = applied


@lru_cache(maxsize=4096)  # per copy and frame while a hand is curled; a hand state gives a few curls only
def finger_rotation(finger: str, curl: float, max_angle_deg: float = 80.0) -> tuple[float, float, float, float]:
    """A finger bone's local rotation (w, x, y, z) for ``curl`` 0…1: about its X axis, the thumb 0.6 as far."""
    a = np.radians(max_angle_deg * curl * (0.6 if finger == "thumb" else 1.0))
    return float(np.cos(a / 2)), float(np.sin(a / 2)), 0.0, 0.0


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


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    return v / n if n > 1e-12 else v


def _descends(parents: np.ndarray, b: int, ancestor: int) -> bool:
    while b >= 0:
        if b == ancestor:
            return True
        b = int(parents[b])
    return False


def remove_ik(obj: bpy.types.Object, *, update: bool = True) -> bool:
    """Undo ``IKRig.setup`` on ``obj``: constraints, limits, empties and collection. False if none was set up.

    ``update=False`` leaves the view layer to be updated by the caller's next evaluation (a bake keys the
    rig and then changes frames: an update here would evaluate the rig, and deform its meshes, once more
    for nothing)."""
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
        for axis, (use, lo, hi, *locked) in axes.items():  # states saved before the hinge lock have no lock
            setattr(pb, f"use_ik_limit_{axis}", bool(use))
            setattr(pb, f"ik_min_{axis}", lo)
            setattr(pb, f"ik_max_{axis}", hi)
            if locked:
                setattr(pb, f"lock_ik_{axis}", bool(locked[0]))
    gone = [bpy.data.objects.get(name) for name in state.get("objects", [])]
    bpy.data.batch_remove([ob for ob in gone if ob is not None])  # one relations update for all, not one each
    coll = bpy.data.collections.get(state.get("collection", ""))
    if coll is not None:
        bpy.data.collections.remove(coll)
    del obj[STATE_KEY]
    if update:
        bpy.context.view_layer.update()  # drop the removed empties from the view layer's object list now
    return True


def has_ik(obj: bpy.types.Object) -> bool:
    return bool(obj is not None and obj.get(STATE_KEY))


def local_from_pose(rest, pose_arm: np.ndarray, bones: np.ndarray | None = None) -> np.ndarray:
    """Local rotations ``(F, B, 4)`` whose FK gives the armature-space pose matrices ``pose_arm (F, B, 4, 4)``.

    ``basis = (parent_pose · parent_rest⁻¹ · rest)⁻¹ · pose`` per bone, rotation part only. Rigid
    matrices (no pose scale, as ``PoseWriter`` writes) are inverted by transposing; any other goes
    through ``np.linalg.inv``. ``bones``: only these bone indices are solved, ``(F, len(bones), 4)``.
    """
    F = pose_arm.shape[0]
    rot = pose_arm[..., :3, :3]
    bones = np.arange(pose_arm.shape[1]) if bones is None else np.asarray(bones, dtype=np.intp)
    used = np.union1d(bones, np.asarray(rest.parents)[bones][np.asarray(rest.parents)[bones] >= 0])
    if np.abs((rot[:, used] * rot[:, used]).sum(-2) - 1.0).max(initial=0.0) > 1e-3:  # a scaled bone: not rigid
        return _local_from_pose_general(rest, pose_arm)[:, bones]
    rest_rot = rest.rest_matrices[bones, :3, :3]
    parents = np.asarray(rest.parents)[bones]
    has_parent = parents >= 0
    parent_rest = rest.rest_matrices[np.maximum(parents, 0), :3, :3]
    # parent_rest⁻¹ · rest per bone (the rest itself for roots, whose parent frame is the armature's)
    rel = np.where(has_parent[:, None, None], np.swapaxes(parent_rest, -1, -2) @ rest_rot, rest_rot)
    out = np.empty((F, len(bones), 4))
    for lo in range(0, F, 2048):  # chunks keep the (F, B, 3, 3) temporaries small
        r = rot[lo:lo + 2048]
        parent = np.where(has_parent[None, :, None, None], r[:, np.maximum(parents, 0)], np.eye(3))
        frame = parent @ rel
        out[lo:lo + 2048] = quat_from_matrix(np.swapaxes(frame, -1, -2) @ r[:, bones])
    return out


def constrained_bones(obj: bpy.types.Object) -> set[str]:
    """Pose bones whose evaluated local rotation may differ from their basis: bones with a constraint,
    every bone of an IK chain, and bones a driver animates. Any other bone's visual key is its basis."""
    pose = obj.pose.bones
    out: set[str] = set()
    for pb in pose:
        for con in pb.constraints:
            out.add(pb.name)
            if con.type == "IK" and not con.mute:
                bone, depth = pb, con.chain_count or len(pose)
                while bone is not None and depth > 0:
                    out.add(bone.name)
                    bone, depth = bone.parent, depth - 1
    drivers = obj.animation_data.drivers if obj.animation_data is not None else ()
    for fc in drivers:
        if fc.data_path.startswith('pose.bones["'):
            out.add(fc.data_path.split('"')[1])
    return out


def _local_from_pose_general(rest, pose_arm: np.ndarray) -> np.ndarray:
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


BATCH_FRAMES = 16
"""Frames the visual bake evaluates per depsgraph update (one temporary copy of the rig each)."""


def take_inputs(ik: IKRig, result, clamp: bool):
    """What both bake paths feed the IK: ``(joints, states, yaw correction (F,), FK quats, roots copy or None)``."""
    joints = getattr(result, "filtered_joints", None)
    states = getattr(result, "filtered_states", None)
    if joints is None:
        joints, states = result.input_joints, result.input_states
    corr = result.yaw_correction_deg if result.yaw_correction_deg is not None else np.zeros(len(result.time))
    roots = None if result.root_location is None else np.array(result.root_location, dtype=np.float64, copy=True)
    quats = clamp_rotations(result.quats, ik.rest.bone_names, ik.limits) if clamp else result.quats
    return joints, states, corr, quats, roots


def run_take(ik: IKRig, writer, result, *, hands=None, clamp: bool = True, progress=None,
             batch: int = BATCH_FRAMES, leave: bool = True):
    """``run_take_steps`` run to its end (``progress(last frame done, frames)`` after each batch)."""
    return drain(run_take_steps(ik, writer, result, hands=hands, clamp=clamp, batch=batch, leave=leave),
                 _last_frame(progress))


def _last_frame(progress):
    """A ``progress(last frame index, frames)`` callback fed from ``(frames done, frames)`` steps."""
    return None if progress is None else (lambda done, total: progress(done - 1, total))


def run_take_steps(ik: IKRig, writer, result, *, hands=None, clamp: bool = True, batch: int = BATCH_FRAMES,
                   leave: bool = True):
    """Pose ``writer``'s rig with IK on over a whole take: ``(local quats (F, B, 4), root (F, 3), contacts (F, 2))``.

    ``result`` is a ``core.pipeline.TakeResult``; the FK pose is first clamped
    to the range-of-motion table (``clamp``), then the constraints refine it.
    The returned rotations (``ik.rest.bone_names`` order) and root locations
    (lifted where planted feet needed it) reproduce the constrained pose as plain FK.

    The targets are computed for the whole take first (vectorised), then ``batch``
    frames are evaluated per depsgraph update on temporary copies of the rig
    (``_EvaluationCopies``); ``batch=1`` — or an iTaSC rig, whose solver keeps state
    between evaluations — takes the frame-by-frame path (``run_take_frames``).

    A generator: it yields ``(frames done, frames)`` after each depsgraph update (at most ``batch``
    frames of Blender work each), so a modal job can spread a bake over its events; ``run_take`` runs it
    at once.

    The rig itself is left as ``run_take_frames`` leaves it (the last frame's pose, targets and curls,
    evaluated); ``leave=False`` skips that on the batched path, for a caller that reads none of it (a bake
    resets the pose and removes the IK after its last performer).
    """
    if batch <= 1 or ik.obj.pose.ik_solver != "LEGACY" or len(result.time) < 2:
        return (yield from run_take_frames_steps(ik, writer, result, hands=hands, clamp=clamp))
    joints, states, corr, quats, roots = take_inputs(ik, result, clamp)
    bases = ik.character_bases_arrays(result.quats, result.root_location)
    ik.targets.reset()
    targets, lifts, curls = ik.compute_take(result.time, joints, states, corr, bases, hands=hands)
    if roots is not None:
        moved = lifts != 0.0
        roots[moved] = roots[moved] + lifts[moved, None] * ik.lift_per_metre
    contacts = np.array([[bool(tg.get(c) and tg[c].locked) for c in ("leg.L", "leg.R")] for tg in targets],
                        dtype=bool).reshape(len(targets), 2)
    fingers = _FingerTrack(ik, curls)
    order = np.array([ik.rest.bone_names.index(pb.name) for pb in ik.obj.pose.bones])
    updates = -(-len(targets) // batch)  # as many depsgraph updates as ``batch`` frames each need ...
    with meshes_off(ik.obj), _EvaluationCopies(ik, writer, -(-len(targets) // updates)) as copies:  # ... no copy more
        placements = _Placements(ik, targets, bases, lifts, copies.effectors)
        written, matrices = yield from _evaluate_in_batches(copies, quats, roots, placements, fingers)
        evaluated = order[copies.bones]
    if leave:
        _leave_like_frames(ik, writer, quats, roots, targets, fingers, bases,
                           float(lifts[-1]) if len(lifts) else 0.0)
    return _visual_rotations(ik, order, written, evaluated, matrices), roots, contacts


def _evaluate_in_batches(copies: "_EvaluationCopies", quats: np.ndarray, roots: np.ndarray | None,
                         placements: "_Placements", fingers: "_FingerTrack"):
    """Every frame through the copies, ``copies.count`` per depsgraph update (a generator: it yields
    ``(frames done, frames)`` after each update).

    Returns ``(written (F, B, 4) float32: each frame's basis rotations in ``obj.pose.bones`` order,
    matrices (F, 16·E) float32: the evaluated pose of the E bones the copies hold, column-major)``.
    """
    F = len(quats)
    written = np.empty((F, len(copies.ik.obj.pose.bones), 4), dtype=np.float32)
    matrices = np.empty((F, 16 * len(copies.bones)), dtype=np.float32)
    view_layer = bpy.context.view_layer
    for start in range(0, F, copies.count):
        stop = min(start + copies.count, F)
        for k, f in enumerate(range(start, stop)):
            written[f] = copies.pose(k, quats[f], None if roots is None else roots[f], placements, fingers, f)
        view_layer.update()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        for k, f in enumerate(range(start, stop)):
            copies.objects[k].evaluated_get(depsgraph).pose.bones.foreach_get("matrix", matrices[f])
        yield stop, F
    return written, matrices


def _visual_rotations(ik: IKRig, order: np.ndarray, written: np.ndarray, evaluated: np.ndarray,
                      matrices: np.ndarray) -> np.ndarray:
    """Local rotations ``(F, B, 4)`` (rest order) that reproduce the evaluated pose as plain FK.

    Bones no constraint reaches key the basis they were given (``written``, pose order ``order``);
    the others what the constraints made of it, from the evaluated matrices of the bones
    ``evaluated`` (rest indices).
    """
    F = len(written)
    local = written[:, np.argsort(order)].astype(np.float64)
    local /= np.linalg.norm(local, axis=-1, keepdims=True)
    local *= np.where(local[..., :1] < 0, -1.0, 1.0)  # w ≥ 0, as local_from_pose gives
    solved = np.array(sorted(ik.rest.bone_names.index(n) for n in constrained_bones(ik.obj)), dtype=np.intp)
    pose_all = np.full((F, len(order), 4, 4), np.nan)  # rest order; bones the copies did not evaluate: NaN
    pose_all[:, evaluated] = matrices.reshape(F, len(evaluated), 4, 4).transpose(0, 1, 3, 2)
    local[:, solved] = local_from_pose(ik.rest, pose_all, bones=solved)
    return local


def run_take_frames(ik: IKRig, writer, result, *, hands=None, clamp: bool = True, progress=None):
    """``run_take`` one frame per depsgraph update on the rig itself (the reference the batched path must match)."""
    return drain(run_take_frames_steps(ik, writer, result, hands=hands, clamp=clamp), _last_frame(progress))


def run_take_frames_steps(ik: IKRig, writer, result, *, hands=None, clamp: bool = True):
    """``run_take_frames`` as a generator: it yields ``(frames done, frames)`` after each frame."""
    obj = ik.obj
    view_layer = bpy.context.view_layer
    joints, states, corr, quats, roots = take_inputs(ik, result, clamp)
    bases = ik.character_bases_many(result.quats, result.root_location)
    order = np.array([ik.rest.bone_names.index(pb.name) for pb in obj.pose.bones])
    F = len(result.time)
    pose_all = np.empty((F, len(order), 4, 4))
    contacts = np.zeros((F, 2), dtype=bool)
    ik.targets.reset()
    with meshes_off(obj):
        for f in range(F):
            # The targets come from numpy FK (``bases``), not from the Blender pose: compute them first,
            # then write the pose once, with the root where the planted feet want it.
            tg = ik.compute(float(result.time[f]), joints[f], states[f], float(corr[f]), bases[f],
                            hands=None if hands is None else hands[f])
            if roots is not None:
                roots[f] = ik.lifted_root(roots[f])
            posed = ik.solve_limbs(quats[f], None if roots is None else roots[f], tg)
            writer.write(posed, None if roots is None else roots[f])
            ik.apply(tg, bases[f])
            contacts[f] = [bool(tg.get(c) and tg[c].locked) for c in ("leg.L", "leg.R")]
            view_layer.update()
            pose_all[f] = evaluated_pose(obj, bpy.context.evaluated_depsgraph_get())
            yield f + 1, F
    local = local_from_pose(ik.rest, pose_all[:, np.argsort(order)])
    return local, roots, contacts


class _Placements:
    """What ``IKRig.apply`` leaves on each constraint after every frame of a take, as arrays.

    ``chains``: per IK chain ``(chain name, influence [F], target location [F][3], pole location [F][3]
    or None)``; ``feet``: per foot ``(chain name, influence [F], rotation [F][4] w-x-y-z)`` — Python
    lists, which Blender's properties take faster than array rows. A value
    ``apply`` does not set in a frame keeps the frame before's (starting from the rig's empties).
    """

    def __init__(self, ik: IKRig, targets: list[dict], bases: dict | None = None, lifts: np.ndarray | None = None,
                 effectors: dict | None = None):
        pose = ik.obj.pose.bones
        self.chains, self.feet = [], []
        frame_bases = None
        for cname, chain in ik.chains.items():
            con = pose[chain.bones[-1]].constraints.get(f"{CONSTRAINT_NAME} {cname}")
            if con is None:
                continue
            chain_targets = [tg.get(cname) for tg in targets]
            influence = [0.0 if t is None else min(max(float(t.influence), 0.0), 1.0) for t in chain_targets]
            aims = [None if t is None else t.target for t in chain_targets]
            effectors = ik.effectors if effectors is None else effectors
            if cname in effectors and bases is not None:
                if frame_bases is None:  # the same for every chain
                    frame_bases = [{k: v[f] for k, v in bases.items()} for f in range(len(targets))]
                aims = [None if t is None else ik.effectors_of(cname, t, frame_bases[f],
                                                                0.0 if lifts is None else float(lifts[f]), effectors)
                        for f, t in enumerate(chain_targets)]
            location = _held(aims, con.target.location)
            pole = None
            if con.pole_target is not None:
                pole = _held([None if t is None else t.pole for t in chain_targets], con.pole_target.location)
            self.chains.append((cname, influence, location, pole))
        for chain_name, (foot, _points) in ik.feet.items():
            con = pose[ik.rest.bone_names[foot]].constraints.get(f"{CONSTRAINT_NAME} {chain_name} foot")
            if con is None:
                continue
            foot_targets = [tg.get(chain_name) for tg in targets]
            placed = [t if t is not None and t.rotation is not None else None for t in foot_targets]
            influence = [0.0 if t is None else min(max(float(t.influence), 0.0), 1.0) for t in placed]
            rotation = _held([None if t is None else _quat_of(t.rotation) for t in placed],
                             con.target.rotation_quaternion)
            self.feet.append((chain_name, influence, rotation))


def _held(values: list, start) -> list[list[float]]:
    """``values`` (one vector or None per frame) with every None replaced by the value before it (``start`` first)."""
    start = np.asarray(start, dtype=np.float64)
    present = np.array([v is not None for v in values], dtype=bool)
    given = [v for v in values if v is not None]
    rows = start[None] if not given else np.vstack([start[None], np.array(given, dtype=np.float64)])
    last = np.maximum.accumulate(np.where(present, np.cumsum(present), 0))  # row of the latest value, 0 = start
    return rows[last].tolist()


class _FingerTrack:
    """The finger curls ``IKRig.apply_fingers`` leaves on the rig after every frame (it writes only on change).

    ``applied[side] (F, 5)``: the curl on the bones after frame f; ``written[side] [F]``: whether
    frame f wrote it; ``version[side] [F]``: how many writes so far (equal numbers, equal curls);
    ``before``: ``IKRig._curls_applied`` as the take starts.
    """

    def __init__(self, ik: IKRig, curls: np.ndarray):
        self.fingers = ik.fingers
        self.before = {side: v.copy() for side, v in ik._curls_applied.items()}
        F = len(curls)
        self.applied, self.written, self.version = {}, {}, {}
        for s, side in enumerate(ik.fingers):
            # Python floats, not a 5-element array per frame: the same doubles, compared as numpy does (a NaN
            # difference makes ``max`` NaN there: not a change).
            before = self.before.get(side)
            last = None if before is None else before.tolist()
            applied, written = [], [False] * F
            for f, curl in enumerate(curls[:, s].tolist()):
                if last is None:
                    changed = True
                else:
                    gaps = [abs(a - b) for a, b in zip(last, curl)]
                    changed = all(g == g for g in gaps) and max(gaps) >= 1e-4
                if changed:
                    last = curl
                    written[f] = True
                applied.append(last)
            self.applied[side] = np.array(applied, dtype=np.float64).reshape(F, 5)
            self.written[side] = written
            self.version[side] = np.cumsum(written).tolist()  # frames with the same number show the same curl

    def state_before(self, f: int) -> dict:
        """``IKRig._curls_applied`` as frame ``f`` starts."""
        if f == 0:
            return {side: v.copy() for side, v in self.before.items()}
        return {side: self.applied[side][f - 1].copy() for side in self.applied}


def _mode_set(mode: str) -> None:
    """``bpy.ops.object.mode_set(mode=mode)`` without the view-layer update that ``bpy.ops`` runs before and
    after every operator: around the edit-mode trim those four updates evaluate the trim's holder, and
    nothing reads it before the copies are built and evaluated (about 2 ms a take). Raises RuntimeError
    where the operator cannot run, as ``bpy.ops`` does."""
    _bpy.ops.call("object.mode_set", {"mode": mode})


class _EvaluationCopies:
    """Temporary copies of an IK rig, so one depsgraph update evaluates several frames (context manager).

    ``count`` copies of the armature object (``Object.copy()``: each has its own pose, constraints and
    the rig's world matrix) go into a collection of their own, every copy with its own target, pole and
    foot empties in place of the rig's. Blender's legacy IK solver starts from the FK pose at every
    evaluation, so a copy evaluated with frame f's pose and targets gives what the rig itself would.

    The copies share one trimmed copy of the Armature data holding only the bones a constraint reaches
    (``constrained_bones``) and their parents — the others cannot change what those evaluate to, and
    their keys are their basis anyway — which halves the cost of an evaluation on a 65-bone rig. The
    trim needs edit mode, so it is skipped (the copies share the rig's own data) unless Blender is in
    object mode. ``bones``: indices into ``obj.pose.bones`` of the copies' pose bones, in their order.
    Copies, empties, trimmed data and the collection are removed on exit, also on an error.
    """

    def __init__(self, ik: IKRig, writer, count: int):
        self.ik = ik
        self.writer = writer
        self.count = max(1, int(count))
        self.objects: list[bpy.types.Object] = []
        self.bones = np.arange(len(ik.obj.pose.bones))
        self._created: list[bpy.types.Object] = []
        self._data: list = []
        self._collection = None
        self._rigs: list[dict] = []
        self.effectors = ik.effectors

    def __enter__(self) -> "_EvaluationCopies":
        try:
            self._build()
        except BaseException:
            self.remove()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.remove()

    def _build(self) -> None:
        obj, ik = self.ik.obj, self.ik
        coll = self._collection = bpy.data.collections.new(f"Kinect IK bake {obj.name}")
        bpy.context.scene.collection.children.link(coll)
        driven_names = self.writer.driven_names
        driven = set(driven_names)
        index = {pb.name: i for i, pb in enumerate(obj.pose.bones)}
        rows = np.array([index[n] for n in driven_names], dtype=np.intp)
        source = np.array([self.writer.bone_names.index(n) for n in driven_names], dtype=np.intp)
        root_name = None if self.writer.root is None else self.writer.root.name
        finger_rows = {side: [(FINGERS.index(finger), finger, index[name], name in driven)
                              for finger, names in fingers.items() for name in names if name in index]
                       for side, fingers in ik.fingers.items()}
        for side in finger_rows.values():
            for _j, _finger, row, _driven in side:
                obj.pose.bones[row].rotation_mode = "QUATERNION"  # as apply_fingers leaves them
        n = len(obj.pose.bones)
        rotations = np.empty(4 * n, dtype=np.float32)
        obj.pose.bones.foreach_get("rotation_quaternion", rotations)
        trimmed = self._trimmed_data(coll, root_name)
        for k in range(self.count):
            copy = obj.copy()
            self._created.append(copy)
            copy.name = f"KR bake {obj.name} {k}"
            if STATE_KEY in copy:
                del copy[STATE_KEY]
            coll.objects.link(copy)
            if trimmed is not None:
                copy.data = trimmed  # rebuilds the copy's pose: the trimmed bones' channels go, the rest stay
        if trimmed is not None:
            self.effectors = ik.effectors_for(trimmed)
            names = [pb.name for pb in self._created[-1].pose.bones]
            self.bones = np.array([index[name] for name in names], dtype=np.intp)
        # No update here: the first batch's builds the depsgraph's relations for the copies and their empties
        # once and evaluates them (an update now would solve every copy's IK once for nothing, and rebuild
        # the relations again at the first batch).
        for k, copy in enumerate(self._created[-self.count:]):
            chains, feet = self._own_targets(copy, k, coll)
            self._rigs.append({"object": copy, "rotations": rotations.reshape(n, 4).copy(), "rows": rows,
                               "source": source, "root": None if root_name is None else copy.pose.bones[root_name],
                               "chains": chains, "feet": feet, "fingers": finger_rows, "curl": {}})
            self.objects.append(copy)

    def _own_targets(self, copy, k: int, coll) -> tuple[list, list]:
        """Point copy ``k``'s IK and foot constraints at empties of its own: ``(chains, feet)`` as lists of
        ``[constraint, target, pole, last influence]`` / ``[constraint, target, last influence]``."""
        ik, pose, name = self.ik, copy.pose.bones, self.ik.obj.name
        chains = []
        for cname, chain in ik.chains.items():
            con = pose[chain.bones[-1]].constraints.get(f"{CONSTRAINT_NAME} {cname}")
            if con is None:
                continue
            con.target = self._empty(coll, f"KR bake {name} {k} {cname} target")
            if con.pole_target is not None:
                con.pole_target = self._empty(coll, f"KR bake {name} {k} {cname} pole")
            chains.append([con, con.target, con.pole_target, None])
        feet = []
        for chain_name, (foot, _points) in ik.feet.items():
            con = pose[ik.rest.bone_names[foot]].constraints.get(f"{CONSTRAINT_NAME} {chain_name} foot")
            if con is None:
                continue
            con.target = self._empty(coll, f"KR bake {name} {k} {chain_name} foot")
            con.target.rotation_mode = "QUATERNION"
            feet.append([con, con.target, None])
        return chains, feet

    def _trimmed_data(self, coll, root_name: str | None):
        """A copy of the rig's Armature data without the bones no constraint reaches, or None (no gain,
        or not in object mode). The active object is given back whatever happens."""
        obj = self.ik.obj
        keep: set[str] = set()
        for name in constrained_bones(obj) | ({root_name} if root_name else set()):
            bone = obj.data.bones.get(name)
            while bone is not None and bone.name not in keep:
                keep.add(bone.name)
                bone = bone.parent
        if len(keep) >= len(obj.data.bones) or bpy.context.mode != "OBJECT":
            return None
        data = obj.data.copy()
        self._data.append(data)
        holder = bpy.data.objects.new(f"KR bake {obj.name} trim", data)
        self._created.append(holder)
        coll.objects.link(holder)
        view_layer = bpy.context.view_layer
        active = view_layer.objects.active
        try:
            view_layer.objects.active = holder
            _mode_set("EDIT")
            try:
                for bone in list(data.edit_bones):
                    if bone.name not in keep:
                        data.edit_bones.remove(bone)
                self._plausible_lengths(data)
            finally:
                _mode_set("OBJECT")
        except RuntimeError:  # edit mode refused here: evaluate the whole rig instead
            return None
        finally:
            view_layer.objects.active = active
        return data if len(data.bones) == len(keep) else None

    def _plausible_lengths(self, data) -> None:
        """In edit mode on the copy's data: bones whose length a file never gave (``RestData.tails`` cut
        them back) get that length, along their own axis, so the solver's effector is the joint. Blender's
        IK cannot place a joint 0.4 m from a knee through a tail 42 m away: the tail lands within its
        tolerance and the joint anywhere. Bones with connected children keep theirs (their tail is a head)."""
        rest = self.ik.rest
        scale = float(rest.unit_scale())
        for eb in data.edit_bones:
            if eb.name not in rest.bone_names or any(c.use_connect for c in eb.children):
                continue
            i = rest.index(eb.name)
            want = float(np.linalg.norm(rest.tails[i] - rest.heads[i]))
            if want > 1e-9 and abs(eb.length - want) * scale > 1e-4:
                eb.length = want

    def _empty(self, coll, name: str) -> bpy.types.Object:
        ob = bpy.data.objects.new(name, None)
        self._created.append(ob)
        coll.objects.link(ob)
        return ob

    def pose(self, k: int, quats: np.ndarray, root: np.ndarray | None, placements: _Placements,
             fingers: _FingerTrack, f: int) -> np.ndarray:
        """Give copy ``k`` frame ``f``: the FK pose (as ``PoseWriter.write``), the finger curls, the
        constraints' influences and targets (as ``IKRig.apply``), in as few property writes as it can.
        Returns the basis rotations written, ``(B, 4)`` float32 in ``obj.pose.bones`` order."""
        rig = self._rigs[k]
        buffer = rig["rotations"]
        buffer[rig["rows"]] = np.asarray(quats)[rig["source"]]
        for side, bones in rig["fingers"].items():
            written = fingers.written[side][f]
            version = fingers.version[side][f]
            changed = written or rig["curl"].get(side) != version
            if not changed or not bones:
                continue
            rig["curl"][side] = version
            curl = fingers.applied[side][f]
            for j, finger, row, driven in bones:
                # A curled bone the writer also drives shows the written pose until the curl changes again.
                if written or (changed and not driven):
                    buffer[row] = finger_rotation(finger, float(curl[j]))
        copy = rig["object"]
        copy.pose.bones.foreach_set("rotation_quaternion", buffer[self.bones].ravel())
        if root is not None and rig["root"] is not None:
            rig["root"].location = tuple(float(v) for v in root)
        copy.update_tag(refresh={"DATA"})  # foreach_set does not tag; DATA is what a pose bone's own update sends
        for slot, (_name, influence, location, pole) in zip(rig["chains"], placements.chains):
            con, target, pole_target, last = slot
            if influence[f] != last:
                con.influence = slot[3] = influence[f]
            target.location = location[f]
            if pole is not None:
                pole_target.location = pole[f]
        for slot, (_name, influence, rotation) in zip(rig["feet"], placements.feet):
            con, target, last = slot
            if influence[f] != last:
                con.influence = slot[2] = influence[f]
            target.rotation_quaternion = rotation[f]
        return buffer

    def remove(self) -> None:
        """Delete every copy, empty and the collection (safe to call twice)."""
        alive = []
        for ob in self._created:
            try:
                ob.name  # noqa: B018 - raises ReferenceError for an object already gone
                alive.append(ob)
            except ReferenceError:
                pass
        bpy.data.batch_remove(alive)  # one relations update for all of them, not one per object
        self._created.clear()
        for data in self._data:
            try:
                bpy.data.armatures.remove(data)
            except ReferenceError:
                pass
        self._data.clear()
        self.objects.clear()
        self._rigs.clear()
        if self._collection is not None:
            try:
                bpy.data.collections.remove(self._collection)
            except ReferenceError:
                pass
            self._collection = None


def _leave_like_frames(ik: IKRig, writer, quats: np.ndarray, roots, targets: list[dict], fingers: _FingerTrack,
                       bases: dict | None = None, lift: float = 0.0):
    """Leave the rig itself as ``run_take_frames`` does: last frame's pose, targets and curls, evaluated."""
    F = len(targets)
    if F == 0:
        return
    pose = ik.obj.pose.bones
    ik._curls_applied = fingers.state_before(F - 1)
    for side, curl in ik._curls_applied.items():
        for finger, names in ik.fingers.get(side, {}).items():
            for name in names:
                if name in pose:
                    pose[name].rotation_quaternion = finger_rotation(finger, float(curl[FINGERS.index(finger)]))
    writer.write(quats[-1], None if roots is None else roots[-1])
    last = None if bases is None else {k: v[-1] for k, v in bases.items()}
    ik.targets.root_lift = lift
    ik.apply(targets[-1], last)
    bpy.context.view_layer.update()


class meshes_off:
    """Context manager: the meshes the armatures ``objs`` deform are not evaluated while a take is baked.

    Their Armature modifiers are switched off in the viewport (the pose does not
    depend on them) and switched back afterwards, even on error. ``hide=True`` also takes those meshes out
    of the depsgraph (``hide_viewport``, given back afterwards), for a caller that changes the scene frame:
    a frame change re-evaluates every object that depends on an animated armature, a mesh whose modifier
    is off included, and one rebuild of the depsgraph's relations costs less than that over a take.
    """

    def __init__(self, *objs, hide: bool = False):
        self.mods, self.hidden = [], []
        for o in bpy.data.objects:
            if o.type != "MESH":
                continue
            mods = [m for m in o.modifiers if m.type == "ARMATURE" and m.object in objs and m.show_viewport]
            self.mods += mods
            if hide and mods and not o.hide_viewport:
                self.hidden.append(o)

    def __enter__(self):
        for m in self.mods:
            m.show_viewport = False
        for o in self.hidden:
            o.hide_viewport = True
        return self

    def __exit__(self, *exc):
        for o in self.hidden:
            o.hide_viewport = False
        for m in self.mods:
            m.show_viewport = True


__all__ = ["IKRig", "remove_ik", "has_ik", "run_take", "run_take_steps", "run_take_frames",
           "run_take_frames_steps", "take_inputs", "local_from_pose",
           "constrained_bones", "BATCH_FRAMES", "finger_bones", "CHAINS", "meshes_off"]
