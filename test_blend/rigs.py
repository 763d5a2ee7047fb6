"""Test-rig definitions as plain data (no bpy): bone sets, hierarchy, rest frames, object transforms.

``fixture_spec(name)`` returns a ``RigSpec`` for every name in ``FIXTURES``;
``build.build_rig(spec)`` turns one into a Blender armature with a body mesh.

* Mixamo rigs come from ``data/ybot_rest.json`` (measured from the real
  YBot.fbx by ``measure_ybot.py``): names, hierarchy, heads, tails, rolls and
  the FBX-import object transform, exactly; variants rename, rescale or
  re-express that skeleton.
* Rigify and Unreal rigs are hand-built on YBot's joint positions following
  those tools' naming (we cannot run the Rigify generator reliably headless;
  the bone sets and parents here follow Rigify's generated-rig conventions in
  simplified form, see README.md).
* Deer, butterfly and plant are hand-built non-humanoids in metres.

Coordinates of the YBot-derived rigs are built in YBot's armature space
(centimetres, +Y up, the character facing +Z) and carried to the target
space by ``RigSpec.edit_transform``, applied to every edit bone with
``EditBone.transform`` (which also carries the roll), so a bone's world frame
stays exactly YBot's whatever the object transform.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parent / "data"
YBOT_JSON = DATA / "ybot_rest.json"
MIXAMO_PREFIX = "mixamorig:"

# Y-up centimetres (FBX armature space) -> Z-up: the 90 degree X rotation the FBX importer puts on the object.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0],
                         [0.0, 0.0, -1.0, 0.0],
                         [0.0, 1.0, 0.0, 0.0],
                         [0.0, 0.0, 0.0, 1.0]])
CM_TO_M = np.diag([0.01, 0.01, 0.01, 1.0])


@dataclass
class BoneSpec:
    """One bone: rest head/tail in the spec's build space (see ``RigSpec``), roll in radians.

    ``align_z`` (3,), when given, replaces ``roll``: the bone's local Z axis is
    turned toward that build-space direction (``EditBone.align_roll``).
    ``radius`` (build units) sizes the body-mesh piece; 0 = no piece.
    ``shape`` is ``"tube"`` (8-sided prism) or ``"panel"`` (flat, ``radius``
    wide along the bone's local X: wings, leaves, petals).
    ``copy_from`` names a bone whose transforms this one copies (a
    COPY_TRANSFORMS constraint, as Rigify's ORG bones follow its controls).
    """

    name: str
    parent: str | None
    head: tuple[float, float, float]
    tail: tuple[float, float, float]
    roll: float = 0.0
    align_z: tuple[float, float, float] | None = None
    use_connect: bool = False
    use_deform: bool = True
    radius: float = 0.0
    shape: str = "tube"
    copy_from: str | None = None


@dataclass
class RigSpec:
    """A whole rig. Bones are listed parents first (a test checks; the builder does not rely on it).

    ``edit_transform (4, 4)`` maps build space to armature space (applied to
    every edit bone after building); ``location``/``rotation_euler`` (XYZ,
    radians)/``scale`` are the armature object's transform.
    """

    name: str
    bones: list[BoneSpec]
    object_name: str = "Armature"
    armature_name: str = "Armature"
    location: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rotation_euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    edit_transform: np.ndarray | None = None
    description: str = ""
    meta: dict = field(default_factory=dict)

    def bone(self, name: str) -> BoneSpec:
        for b in self.bones:
            if b.name == name:
                return b
        raise KeyError(f"rig {self.name!r} has no bone {name!r}")


# --------------------------------------------------------------------------- rest frames without Blender

def bone_frame(direction: np.ndarray, roll: float) -> np.ndarray:
    """A bone's rest rotation (3, 3) from its unit direction and roll, as Blender computes it.

    Columns are the bone's X, Y (= ``direction``), Z axes. Follows Blender's
    ``vec_roll_to_mat3_normalized``: the least rotation taking +Y to the
    direction (with its guards near -Y), then the roll about the bone.
    """
    x, y, z = (float(c) for c in direction)
    theta = 1.0 + y
    theta_alt = x * x + z * z
    if theta > 6.1e-3 or theta_alt > 2.5e-4 ** 2:
        if theta <= 6.1e-3:
            theta = theta_alt * 0.5 + theta_alt * theta_alt * 0.125
        base = np.array([[1.0 - x * x / theta, x, -x * z / theta],
                         [-x, y, -z],
                         [-x * z / theta, z, 1.0 - z * z / theta]])
    else:
        base = np.diag([-1.0, -1.0, 1.0])
    c, s = math.cos(roll), math.sin(roll)
    roll_about_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return base @ roll_about_y


def roll_toward(direction: np.ndarray, z_hint) -> float:
    """The roll that turns a bone's Z axis toward ``z_hint`` (what ``EditBone.align_roll`` does)."""
    frame0 = bone_frame(direction, 0.0)
    hint = np.asarray(z_hint, dtype=float)
    return math.atan2(float(hint @ frame0[:, 0]), float(hint @ frame0[:, 2]))


def object_matrix(spec: RigSpec) -> np.ndarray:
    """The armature object's world matrix (4, 4) from the spec's location, XYZ Euler and scale."""
    ax, ay, az = spec.rotation_euler
    rx = np.array([[1, 0, 0], [0, math.cos(ax), -math.sin(ax)], [0, math.sin(ax), math.cos(ax)]])
    ry = np.array([[math.cos(ay), 0, math.sin(ay)], [0, 1, 0], [-math.sin(ay), 0, math.cos(ay)]])
    rz = np.array([[math.cos(az), -math.sin(az), 0], [math.sin(az), math.cos(az), 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3] = rz @ ry @ rx @ np.diag(spec.scale)
    m[:3, 3] = spec.location
    return m


def rest_from_spec(spec: RigSpec):
    """``core.rig.RestData`` of a spec computed in numpy, without Blender (for plain-pytest tests).

    Matches ``kinect_retarget.blender.rig.rest.rest_data(build_rig(spec))`` to
    float32 precision (a bpy test checks every fixture).
    """
    from kinect_retarget.core.rig import RestData

    transform = np.eye(4) if spec.edit_transform is None else np.asarray(spec.edit_transform, dtype=float)
    unit = float(np.cbrt(abs(np.linalg.det(transform[:3, :3]))))
    turn = transform[:3, :3] / unit
    names = [b.name for b in spec.bones]
    index = {n: i for i, n in enumerate(names)}
    matrices = np.zeros((len(names), 4, 4))
    tails = np.zeros((len(names), 3))
    for i, b in enumerate(spec.bones):
        head, tail = np.asarray(b.head, float), np.asarray(b.tail, float)
        direction = (tail - head) / np.linalg.norm(tail - head)
        roll = b.roll if b.align_z is None else roll_toward(direction, b.align_z)
        matrices[i, :3, :3] = turn @ bone_frame(direction, roll)
        matrices[i, :3, 3] = (transform @ np.r_[head, 1.0])[:3]
        matrices[i, 3, 3] = 1.0
        tails[i] = (transform @ np.r_[tail, 1.0])[:3]
    parents = [-1 if b.parent is None else index[b.parent] for b in spec.bones]
    order = _parents_first(parents)
    position = {old: new for new, old in enumerate(order)}
    return RestData(bone_names=[names[i] for i in order],
                    parents=[-1 if parents[i] < 0 else position[parents[i]] for i in order],
                    rest_matrices=matrices[order], tails=tails[order], object_matrix=object_matrix(spec),
                    name=spec.object_name)


def _parents_first(parents: list[int]) -> list[int]:
    """Depth-first order (Blender's), children in listed order."""
    children: dict[int, list[int]] = {i: [] for i in range(len(parents))}
    for i, p in enumerate(parents):
        if p >= 0:
            children[p].append(i)
    order: list[int] = []
    stack = [i for i, p in enumerate(parents) if p < 0][::-1]
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children[i]))
    return order


def fixture_rest(name: str):
    """``RestData`` of fixture ``name`` without Blender: ``rest_from_spec(fixture_spec(name))``."""
    return rest_from_spec(fixture_spec(name))


# --------------------------------------------------------------------------- YBot data

_YBOT_CACHE: dict | None = None


def ybot_data() -> dict:
    """The measured YBot rest skeleton (``data/ybot_rest.json``), parsed once."""
    global _YBOT_CACHE
    if _YBOT_CACHE is None:
        _YBOT_CACHE = json.loads(YBOT_JSON.read_text())
    return _YBOT_CACHE


def ybot_joints() -> dict[str, np.ndarray]:
    """YBot heads by unprefixed name (``"LeftArm"`` …) in its armature space (cm, +Y up), plus ``<name>.tail``."""
    joints = {}
    for b in ybot_data()["bones"]:
        base = b["name"][len(MIXAMO_PREFIX):]
        joints[base] = np.array(b["head"])
        joints[base + ".tail"] = np.array(b["tail"])
    return joints


def _mixamo_region(base: str) -> str:
    if any(k in base for k in ("UpLeg", "Leg", "Foot", "Toe")):
        return "legs"
    if any(k in base for k in ("Shoulder", "Arm", "Hand")):
        return "arms"
    if "Head" in base or "Eye" in base:
        return "head"
    return "torso"


# Length factors per body region for the other-proportions fixtures.
PROPORTIONS = {
    "short": {"torso": 0.86, "legs": 0.78, "arms": 0.85, "head": 0.96},
    "tall": {"torso": 1.10, "legs": 1.20, "arms": 1.12, "head": 1.02},
    "long_arms": {"torso": 1.0, "legs": 1.0, "arms": 1.35, "head": 1.0},
}


def _is_end_bone(base: str) -> bool:
    """Mixamo's leaf bones (HeadTop_End, Toe_End, finger 4s): no skin of their own."""
    return base.endswith("_End") or (base[-1:] == "4" and "Hand" in base)


def _ybot_bone_specs() -> list[BoneSpec]:
    """YBot's bones, unprefixed names, exactly as measured (build space = YBot armature space)."""
    radii = ybot_data()["body"]["radii"]
    specs = []
    by_name = {}
    for b in ybot_data()["bones"]:
        base = b["name"][len(MIXAMO_PREFIX):]
        parent = b["parent"][len(MIXAMO_PREFIX):] if b["parent"] else None
        radius = radii.get(b["name"])
        if radius is None:
            radius = 0.0 if _is_end_bone(base) else 0.5 * by_name[parent].radius
        spec = BoneSpec(base, parent, tuple(b["head"]), tuple(b["tail"]), roll=b["roll"],
                        use_connect=b["use_connect"], use_deform=b["use_deform"], radius=radius)
        specs.append(spec)
        by_name[base] = spec
    return specs


def _rescale(specs: list[BoneSpec], factors: dict[str, float]) -> list[BoneSpec]:
    """The skeleton with each region's lengths scaled, directions and rolls kept, feet on the same floor.

    A child's head moves with its parent's factor (so connected chains stay
    connected); its own length takes its region's factor.
    """
    by_name = {s.name: s for s in specs}
    new_heads: dict[str, np.ndarray] = {}
    out = []
    for s in specs:
        f_own = factors[_mixamo_region(s.name)]
        head, tail = np.array(s.head), np.array(s.tail)
        if s.parent is None:
            new_head = head * np.array([1.0, factors["legs"], 1.0])
        else:
            p = by_name[s.parent]
            f_parent = factors[_mixamo_region(p.name)]
            new_head = new_heads[p.name] + f_parent * (head - np.array(p.head))
        new_heads[s.name] = new_head
        new_tail = new_head + f_own * (tail - head)
        out.append(replace(s, head=tuple(new_head), tail=tuple(new_tail), radius=s.radius * math.sqrt(f_own)))
    # Keep the soles where YBot's are: shift everything vertically by the change of the lowest tail.
    old_floor = min(min(s.head[1], s.tail[1]) for s in specs)
    new_floor = min(min(s.head[1], s.tail[1]) for s in out)
    dy = old_floor - new_floor
    return [replace(s, head=(s.head[0], s.head[1] + dy, s.head[2]), tail=(s.tail[0], s.tail[1] + dy, s.tail[2]))
            for s in out]


def _eye_bones(specs: list[BoneSpec]) -> list[BoneSpec]:
    """LeftEye/RightEye under Head, as Mixamo characters with faces carry them (build space, cm)."""
    head = np.array(next(s for s in specs if s.name == "Head").head)
    eyes = []
    for side, x in (("Left", 3.2), ("Right", -3.2)):
        h = head + np.array([x, 9.8, 8.6])
        eyes.append(BoneSpec(f"{side}Eye", "Head", tuple(h), tuple(h + np.array([0.0, 0.0, 2.0])),
                             align_z=(0.0, 1.0, 0.0), radius=1.2))
    return eyes


def mixamo_spec(prefix: str = MIXAMO_PREFIX, *, proportions: str | dict | None = None, style: str = "fbx",
                unprefixed: tuple[str, ...] | list[str] = (), eyes: bool = False,
                roll_seed: int | None = None, name: str | None = None) -> RigSpec:
    """The Mixamo (YBot) rig with bone names ``prefix + base`` (e.g. ``"mixamorig1:"``, ``""``).

    ``proportions``: a key of ``PROPORTIONS`` or a ``{region: factor}`` dict
    (regions torso, legs, arms, head). ``style``: ``"fbx"`` = as Blender's FBX
    importer leaves YBot (armature space Y-up centimetres, object scale 0.01
    rotated 90 degrees about X); ``"gltf"`` = as held-out glTF Mixamo rigs
    import (armature space Z-up centimetres, object scale 0.01, no rotation;
    same world rest pose). ``unprefixed``: base names that keep no prefix
    (some glTF imports drop it on a few bones). ``eyes``: add LeftEye/RightEye.
    ``roll_seed``: give every bone a random roll (uniform over a full turn,
    seeded) instead of YBot's — same heads and tails, arbitrary bone frames.
    """
    specs = _ybot_bone_specs()
    if proportions is not None:
        factors = PROPORTIONS[proportions] if isinstance(proportions, str) else {
            "torso": 1.0, "legs": 1.0, "arms": 1.0, "head": 1.0, **proportions}
        specs = _rescale(specs, factors)
    if roll_seed is not None:
        rolls = np.random.default_rng(roll_seed).uniform(-math.pi, math.pi, len(specs))
        specs = [replace(s, roll=float(r)) for s, r in zip(specs, rolls)]
    if eyes:
        # Right after the head's subtree, so the list stays in Blender's depth-first bone order.
        after = next(k for k, s in enumerate(specs) if s.name == "HeadTop_End") + 1
        specs = specs[:after] + _eye_bones(specs) + specs[after:]
    unprefixed = set(unprefixed)
    unknown = unprefixed - {s.name for s in specs}
    if unknown:
        raise KeyError(f"unprefixed names {sorted(unknown)} are not Mixamo bones")

    def renamed(base: str | None) -> str | None:
        return None if base is None else (base if base in unprefixed else prefix + base)

    bones = [replace(s, name=renamed(s.name), parent=renamed(s.parent)) for s in specs]
    if style == "fbx":
        obj = ybot_data()["object"]
        transform = dict(rotation_euler=tuple(obj["rotation_euler"]), scale=tuple(obj["scale"]),
                         location=tuple(obj["location"]), edit_transform=None)
    elif style == "gltf":
        transform = dict(rotation_euler=(0.0, 0.0, 0.0), scale=(0.01, 0.01, 0.01), location=(0.0, 0.0, 0.0),
                         edit_transform=Y_UP_TO_Z_UP)
    else:
        raise ValueError(f"style must be 'fbx' or 'gltf', not {style!r}")
    return RigSpec(name=name or "mixamo", bones=bones, description=f"Mixamo YBot skeleton, prefix {prefix!r}, "
                   f"{style} import transform", meta={"prefix": prefix, "style": style,
                                                      "proportions": proportions, "family": "mixamo"},
                   **transform)


# --------------------------------------------------------------------------- humanoids on YBot's joints

SIDES = (("Left", "L", "l"), ("Right", "R", "r"))
FINGERS = (("Thumb", "thumb", "thumb"), ("Index", "f_index", "index"), ("Middle", "f_middle", "middle"),
           ("Ring", "f_ring", "ring"), ("Pinky", "f_pinky", "pinky"))
FORWARD = (0.0, 0.0, 1.0)   # the character's front in YBot's build space
UP = (0.0, 1.0, 0.0)


def _radius_cm(base: str) -> float:
    return ybot_data()["body"]["radii"].get(MIXAMO_PREFIX + base, 0.0)


def _ybot_roll(base: str) -> float:
    for b in ybot_data()["bones"]:
        if b["name"] == MIXAMO_PREFIX + base:
            return b["roll"]
    raise KeyError(base)


def _tup(v) -> tuple[float, float, float]:
    return tuple(float(x) for x in v)


def _metarig_bones(j: dict[str, np.ndarray]) -> list[dict]:
    """Rigify human metarig bones on YBot's joints: dicts of BoneSpec fields plus ``ybot`` (the matching YBot bone).

    Build space = YBot armature space (cm, +Y up, facing +Z).
    """
    neck_mid = 0.5 * (j["Neck"] + j["Head"])
    bones = [
        dict(name="spine", parent=None, head=j["Hips"], tail=j["Spine"], radius=_radius_cm("Hips")),
        dict(name="spine.001", parent="spine", head=j["Spine"], tail=j["Spine1"], use_connect=True,
             ybot="Spine", radius=_radius_cm("Spine")),
        dict(name="spine.002", parent="spine.001", head=j["Spine1"], tail=j["Spine2"], use_connect=True,
             ybot="Spine1", radius=_radius_cm("Spine1")),
        dict(name="spine.003", parent="spine.002", head=j["Spine2"], tail=j["Neck"], use_connect=True,
             radius=_radius_cm("Spine2")),
        dict(name="spine.004", parent="spine.003", head=j["Neck"], tail=neck_mid, use_connect=True, radius=4.4),
        dict(name="spine.005", parent="spine.004", head=neck_mid, tail=j["Head"], use_connect=True, radius=4.4),
        dict(name="spine.006", parent="spine.005", head=j["Head"], tail=j["HeadTop_End"], use_connect=True,
             ybot="Head", radius=_radius_cm("Head")),
    ]
    for side, s, _ in SIDES:
        sign = 1.0 if s == "L" else -1.0
        bones += [
            dict(name=f"breast.{s}", parent="spine.003", head=j["Spine2"] + [sign * 9.0, -2.0, 8.0],
                 tail=j["Spine2"] + [sign * 9.0, -2.0, 16.0], align_z=UP, use_deform=False),
            dict(name=f"pelvis.{s}", parent="spine", head=j["Hips"], tail=j["Hips"] + [sign * 14.0, 8.0, -2.0],
                 align_z=FORWARD, use_deform=False),
            dict(name=f"shoulder.{s}", parent="spine.003", head=j[f"{side}Shoulder"], tail=j[f"{side}Arm"],
                 ybot=f"{side}Shoulder", radius=_radius_cm(f"{side}Shoulder")),
            dict(name=f"upper_arm.{s}", parent=f"shoulder.{s}", head=j[f"{side}Arm"], tail=j[f"{side}ForeArm"],
                 ybot=f"{side}Arm", radius=_radius_cm(f"{side}Arm")),
            dict(name=f"forearm.{s}", parent=f"upper_arm.{s}", head=j[f"{side}ForeArm"], tail=j[f"{side}Hand"],
                 use_connect=True, ybot=f"{side}ForeArm", radius=_radius_cm(f"{side}ForeArm")),
            dict(name=f"hand.{s}", parent=f"forearm.{s}", head=j[f"{side}Hand"],
                 tail=j[f"{side}HandMiddle1"], use_connect=True, ybot=f"{side}Hand",
                 radius=_radius_cm(f"{side}Hand")),
        ]
        # Index first: its palm.01 carries the thumb too (parents before children). palm.01-04 = index-pinky.
        for n, (finger, rig_finger, _) in sorted(enumerate(FINGERS), key=lambda item: item[0] != 1):
            palm = f"palm.0{n}.{s}" if finger != "Thumb" else None
            if palm is not None:
                bones.append(dict(name=palm, parent=f"hand.{s}", head=j[f"{side}Hand"],
                                  tail=j[f"{side}Hand{finger}1"], ybot=f"{side}Hand", radius=1.6))
            for k in (1, 2, 3):
                base = f"{side}Hand{finger}{k}"
                parent = f"{rig_finger}.0{k - 1}.{s}" if k > 1 else (palm or f"palm.01.{s}")
                bones.append(dict(name=f"{rig_finger}.0{k}.{s}", parent=parent, head=j[base],
                                  tail=j[f"{side}Hand{finger}{k + 1}"], use_connect=k > 1, ybot=base,
                                  radius=_radius_cm(base)))
        foot = j[f"{side}Foot"]
        heel = np.array([foot[0], 0.0, foot[2] - 6.0])
        bones += [
            dict(name=f"thigh.{s}", parent="spine", head=j[f"{side}UpLeg"], tail=j[f"{side}Leg"],
                 ybot=f"{side}UpLeg", radius=_radius_cm(f"{side}UpLeg")),
            dict(name=f"shin.{s}", parent=f"thigh.{s}", head=j[f"{side}Leg"], tail=j[f"{side}Foot"],
                 use_connect=True, ybot=f"{side}Leg", radius=_radius_cm(f"{side}Leg")),
            dict(name=f"foot.{s}", parent=f"shin.{s}", head=j[f"{side}Foot"], tail=j[f"{side}ToeBase"],
                 use_connect=True, ybot=f"{side}Foot", radius=_radius_cm(f"{side}Foot")),
            dict(name=f"toe.{s}", parent=f"foot.{s}", head=j[f"{side}ToeBase"], tail=j[f"{side}Toe_End"],
                 use_connect=True, ybot=f"{side}ToeBase", radius=_radius_cm(f"{side}ToeBase")),
            dict(name=f"heel.02.{s}", parent=f"foot.{s}", head=heel - [4.0, 0.0, 0.0],
                 tail=heel + [4.0, 0.0, 0.0], align_z=UP, use_deform=False),
        ]
    return bones


def _to_spec(d: dict, **changes) -> BoneSpec:
    """A BoneSpec from a bone dict: roll copied from the YBot bone it matches, else aligned to a hint."""
    d = {**d, **changes}
    ybot = d.pop("ybot", None)
    head, tail = np.asarray(d.pop("head"), float), np.asarray(d.pop("tail"), float)
    if "align_z" not in d and ybot is None:
        axis = (tail - head) / np.linalg.norm(tail - head)
        d["align_z"] = FORWARD if abs(axis[2]) < 0.9 else UP
    if ybot is not None and "align_z" not in d:
        d["roll"] = _ybot_roll(ybot)
    return BoneSpec(head=_tup(head), tail=_tup(tail), **d)


def _humanoid_transform(units: str) -> dict:
    """Object transform for a Z-up humanoid built in YBot space: metres identity, or cm at object scale 0.01."""
    if units == "m":
        return dict(edit_transform=CM_TO_M @ Y_UP_TO_Z_UP)
    return dict(edit_transform=Y_UP_TO_Z_UP, scale=(0.01, 0.01, 0.01))


def rigify_metarig_spec() -> RigSpec:
    """Rigify's human metarig names (spine … spine.006, upper_arm.L, thigh.L …) on YBot's joints, metres."""
    j = ybot_joints()
    bones = [_to_spec(d) for d in _metarig_bones(j)]
    return RigSpec(name="rigify_metarig", bones=bones, object_name="metarig", armature_name="metarig",
                   description="Rigify human metarig bone names and hierarchy on YBot's proportions",
                   meta={"family": "rigify_metarig"}, **_humanoid_transform("m"))


# The generated rig's FK controls share their ORG bone's rest frame (Rigify copies it from the metarig).
RIGIFY_FK = {"upper_arm": "upper_arm_fk", "forearm": "forearm_fk", "hand": "hand_fk",
             "thigh": "thigh_fk", "shin": "shin_fk", "foot": "foot_fk", "toe": "toe_fk"}


def rigify_spec() -> RigSpec:
    """A Rigify generated-rig bone set (controls, ORG-, DEF-, a few MCH-) on YBot's joints, metres.

    Simplified from what the generator makes: controls are parented directly
    (Rigify routes them through MCH parent bones), each ORG bone copies its
    control's transforms (COPY_TRANSFORMS) and each DEF bone is a child of
    its ORG bone, so posing the FK controls moves the skin just as in a
    generated rig.
    """
    j = ybot_joints()
    meta = {d["name"]: d for d in _metarig_bones(j)}
    bones: list[BoneSpec] = []

    def add(d: dict, **changes) -> None:
        bones.append(_to_spec(d, **changes))

    def frame(meta_name: str) -> dict:
        m = meta[meta_name]
        return {k: m[k] for k in ("head", "tail", "ybot", "align_z") if k in m}

    pivot = j["Spine"]
    add(dict(name="root", parent=None, head=[0.0, 0.0, 0.0], tail=[0.0, 0.0, -50.0], align_z=UP),
        use_deform=False)
    add(dict(name="torso", parent="root", head=pivot, tail=pivot + [0.0, 0.0, -30.0], align_z=UP),
        use_deform=False)
    add(dict(name="hips", parent="torso", head=pivot, tail=j["Hips"]), use_deform=False)
    add(dict(name="chest", parent="torso", head=pivot, tail=j["Spine2"]), use_deform=False)
    add(dict(name="MCH-spine", parent="hips", head=pivot, tail=j["Hips"]), use_deform=False)
    add(dict(name="spine_fk", parent="MCH-spine", head=pivot, tail=j["Hips"]), use_deform=False)
    add(dict(name="spine_fk.001", parent="torso", **frame("spine.001")), use_deform=False)
    add(dict(name="spine_fk.002", parent="spine_fk.001", **frame("spine.002")), use_deform=False, use_connect=True)
    add(dict(name="spine_fk.003", parent="spine_fk.002", **frame("spine.003")), use_deform=False, use_connect=True)
    add(dict(name="neck", parent="spine_fk.003", head=j["Neck"], tail=j["Head"]), use_deform=False)
    add(dict(name="head", parent="neck", **frame("spine.006")), use_deform=False)
    for side, s, _ in SIDES:
        add(dict(name=f"shoulder.{s}", parent="spine_fk.003", **frame(f"shoulder.{s}")), use_deform=False)
        add(dict(name=f"upper_arm_parent.{s}", parent="root", head=j[f"{side}Hand"],
                 tail=j[f"{side}Hand"] + [0.0, 8.0, 0.0], align_z=FORWARD), use_deform=False)
        add(dict(name=f"upper_arm_fk.{s}", parent=f"shoulder.{s}", **frame(f"upper_arm.{s}")), use_deform=False)
        add(dict(name=f"forearm_fk.{s}", parent=f"upper_arm_fk.{s}", **frame(f"forearm.{s}")),
            use_deform=False, use_connect=True)
        add(dict(name=f"hand_fk.{s}", parent=f"forearm_fk.{s}", **frame(f"hand.{s}")), use_deform=False)
        add(dict(name=f"upper_arm_ik.{s}", parent=f"shoulder.{s}", **frame(f"upper_arm.{s}")), use_deform=False)
        add(dict(name=f"hand_ik.{s}", parent="root", **frame(f"hand.{s}")), use_deform=False)
        elbow = j[f"{side}ForeArm"]
        add(dict(name=f"upper_arm_ik_target.{s}", parent="root", head=elbow + [0.0, 0.0, -40.0],
                 tail=elbow + [0.0, 0.0, -45.0], align_z=UP), use_deform=False)
        for finger, rig_finger, _ in FINGERS:
            for k in (1, 2, 3):
                n = f"{rig_finger}.0{k}.{s}"
                parent = f"{rig_finger}.0{k - 1}.{s}" if k > 1 else f"ORG-{meta[n]['parent']}"
                add(dict(name=n, parent=parent, **frame(n)), use_deform=False, use_connect=k > 1)
        add(dict(name=f"thigh_parent.{s}", parent="root", head=j[f"{side}Foot"],
                 tail=j[f"{side}Foot"] + [0.0, 8.0, 0.0], align_z=FORWARD), use_deform=False)
        add(dict(name=f"thigh_fk.{s}", parent="hips", **frame(f"thigh.{s}")), use_deform=False)
        add(dict(name=f"shin_fk.{s}", parent=f"thigh_fk.{s}", **frame(f"shin.{s}")),
            use_deform=False, use_connect=True)
        add(dict(name=f"foot_fk.{s}", parent=f"shin_fk.{s}", **frame(f"foot.{s}")),
            use_deform=False, use_connect=True)
        add(dict(name=f"toe_fk.{s}", parent=f"foot_fk.{s}", **frame(f"toe.{s}")),
            use_deform=False, use_connect=True)
        add(dict(name=f"thigh_ik.{s}", parent="hips", **frame(f"thigh.{s}")), use_deform=False)
        add(dict(name=f"foot_ik.{s}", parent="root", **frame(f"foot.{s}")), use_deform=False)
        add(dict(name=f"foot_heel_ik.{s}", parent=f"foot_ik.{s}", **frame(f"heel.02.{s}")), use_deform=False)
        add(dict(name=f"toe_ik.{s}", parent=f"foot_heel_ik.{s}", **frame(f"toe.{s}")), use_deform=False)
        knee = j[f"{side}Leg"]
        add(dict(name=f"thigh_ik_target.{s}", parent="root", head=knee + [0.0, 0.0, 40.0],
                 tail=knee + [0.0, 0.0, 45.0], align_z=UP), use_deform=False)
    # ORG bones: the metarig's bones and hierarchy, each following a control.
    org = []
    # ORG-spine follows the hips control and the neck bones the neck control (both are reversed or span two
    # metarig bones, so they cannot be copied frame for frame); the rest copy their control's transforms.
    org_parent = {"spine": "hips", "spine.004": "neck"}
    for name, d in meta.items():
        parent = org_parent.get(name) or f"ORG-{d['parent']}"
        org.append(_to_spec(d, name=f"ORG-{name}", parent=parent, use_deform=False,
                            use_connect=d.get("use_connect", False) and name not in org_parent,
                            copy_from=_rigify_control(name), radius=0.0))
    deform = []
    for name, d in meta.items():
        if not d.get("use_deform", True) or name.startswith("palm"):
            continue
        splits = 2 if name.split(".")[0] in ("upper_arm", "forearm", "thigh", "shin") else 1
        head, tail = np.asarray(d["head"], float), np.asarray(d["tail"], float)
        for k in range(splits):
            a, b = head + (tail - head) * k / splits, head + (tail - head) * (k + 1) / splits
            deform.append(_to_spec(d, name=f"DEF-{name}" + (f".{k:03d}" if k else ""), parent=f"ORG-{name}",
                                   head=a, tail=b, use_connect=False, use_deform=True))
    # Parents first: controls that sit under ORG bones (the fingers) go after the ORG block.
    controls_top = [b for b in bones if not (b.parent or "").startswith("ORG-") and
                    not any(b.name.startswith(f[1]) or b.name.startswith("thumb") for f in FINGERS)]
    fingers = [b for b in bones if b not in controls_top]
    ordered = controls_top + org + fingers + deform
    return RigSpec(name="rigify", bones=ordered, object_name="rig", armature_name="rig",
                   description="Rigify generated-rig naming (FK/IK controls, ORG-, DEF-, MCH-) on YBot's joints",
                   meta={"family": "rigify"}, **_humanoid_transform("m"))


def _rigify_control(meta_name: str) -> str | None:
    """The generated-rig control an ORG bone follows (None: it just follows its parent)."""
    stem, _, side = meta_name.partition(".")
    if stem in RIGIFY_FK:
        return f"{RIGIFY_FK[stem]}.{side}"
    if stem in ("shoulder",) or stem.startswith("f_") or stem == "thumb":
        return meta_name
    return {"spine.001": "spine_fk.001", "spine.002": "spine_fk.002", "spine.003": "spine_fk.003",
            "spine.006": "head"}.get(meta_name)


def unreal_spec() -> RigSpec:
    """UE4 mannequin bone names (root, pelvis, spine_01 … ball_r, twist and IK bones) on YBot's joints.

    Armature space Z-up centimetres at object scale 0.01 (no rotation).
    """
    j = ybot_joints()
    bones = [
        dict(name="root", parent=None, head=[0.0, 0.0, 0.0], tail=[0.0, 0.0, -30.0], align_z=UP, use_deform=False),
        dict(name="pelvis", parent="root", head=j["Hips"], tail=j["Spine"], radius=_radius_cm("Hips")),
        dict(name="spine_01", parent="pelvis", head=j["Spine"], tail=j["Spine1"], ybot="Spine",
             radius=_radius_cm("Spine")),
        dict(name="spine_02", parent="spine_01", head=j["Spine1"], tail=j["Spine2"], ybot="Spine1",
             use_connect=True, radius=_radius_cm("Spine1")),
        dict(name="spine_03", parent="spine_02", head=j["Spine2"], tail=j["Neck"], use_connect=True,
             radius=_radius_cm("Spine2")),
        dict(name="neck_01", parent="spine_03", head=j["Neck"], tail=j["Head"], use_connect=True, radius=4.4),
        dict(name="head", parent="neck_01", head=j["Head"], tail=j["HeadTop_End"], ybot="Head", use_connect=True,
             radius=_radius_cm("Head")),
    ]
    for side, _, s in SIDES:
        bones += [
            dict(name=f"clavicle_{s}", parent="spine_03", head=j[f"{side}Shoulder"], tail=j[f"{side}Arm"],
                 ybot=f"{side}Shoulder", radius=_radius_cm(f"{side}Shoulder")),
            dict(name=f"upperarm_{s}", parent=f"clavicle_{s}", head=j[f"{side}Arm"], tail=j[f"{side}ForeArm"],
                 ybot=f"{side}Arm", use_connect=True, radius=_radius_cm(f"{side}Arm")),
            dict(name=f"lowerarm_{s}", parent=f"upperarm_{s}", head=j[f"{side}ForeArm"], tail=j[f"{side}Hand"],
                 ybot=f"{side}ForeArm", use_connect=True, radius=_radius_cm(f"{side}ForeArm")),
            dict(name=f"hand_{s}", parent=f"lowerarm_{s}", head=j[f"{side}Hand"],
                 tail=j[f"{side}HandMiddle1"], ybot=f"{side}Hand", use_connect=True,
                 radius=_radius_cm(f"{side}Hand")),
        ]
        for finger, _, ue in FINGERS:
            for k in (1, 2, 3):
                base = f"{side}Hand{finger}{k}"
                bones.append(dict(name=f"{ue}_0{k}_{s}", parent=f"{ue}_0{k - 1}_{s}" if k > 1 else f"hand_{s}",
                                  head=j[base], tail=j[f"{side}Hand{finger}{k + 1}"], ybot=base,
                                  use_connect=k > 1, radius=_radius_cm(base)))
        for twist, limb, a, b in (("upperarm_twist_01", "upperarm", "Arm", "ForeArm"),
                                  ("lowerarm_twist_01", "lowerarm", "ForeArm", "Hand")):
            mid = 0.5 * (j[f"{side}{a}"] + j[f"{side}{b}"])
            bones.append(dict(name=f"{twist}_{s}", parent=f"{limb}_{s}", head=mid,
                              tail=mid + 0.4 * (j[f"{side}{b}"] - j[f"{side}{a}"]), ybot=f"{side}{a}"))
        bones += [
            dict(name=f"thigh_{s}", parent="pelvis", head=j[f"{side}UpLeg"], tail=j[f"{side}Leg"],
                 ybot=f"{side}UpLeg", radius=_radius_cm(f"{side}UpLeg")),
            dict(name=f"calf_{s}", parent=f"thigh_{s}", head=j[f"{side}Leg"], tail=j[f"{side}Foot"],
                 ybot=f"{side}Leg", use_connect=True, radius=_radius_cm(f"{side}Leg")),
            dict(name=f"foot_{s}", parent=f"calf_{s}", head=j[f"{side}Foot"], tail=j[f"{side}ToeBase"],
                 ybot=f"{side}Foot", use_connect=True, radius=_radius_cm(f"{side}Foot")),
            dict(name=f"ball_{s}", parent=f"foot_{s}", head=j[f"{side}ToeBase"], tail=j[f"{side}Toe_End"],
                 ybot=f"{side}ToeBase", use_connect=True, radius=_radius_cm(f"{side}ToeBase")),
        ]
        for twist, limb, a, b in (("thigh_twist_01", "thigh", "UpLeg", "Leg"),
                                  ("calf_twist_01", "calf", "Leg", "Foot")):
            mid = 0.5 * (j[f"{side}{a}"] + j[f"{side}{b}"])
            bones.append(dict(name=f"{twist}_{s}", parent=f"{limb}_{s}", head=mid,
                              tail=mid + 0.4 * (j[f"{side}{b}"] - j[f"{side}{a}"]), ybot=f"{side}{a}"))
    bones.append(dict(name="ik_foot_root", parent="root", head=[0.0, 0.0, 0.0], tail=[0.0, 20.0, 0.0],
                      align_z=FORWARD, use_deform=False))
    bones.append(dict(name="ik_hand_root", parent="root", head=[0.0, 0.0, 0.0], tail=[0.0, 20.0, 0.0],
                      align_z=FORWARD, use_deform=False))
    bones.append(dict(name="ik_hand_gun", parent="ik_hand_root", head=j["RightHand"],
                      tail=j["RightHand"] + [0.0, 10.0, 0.0], align_z=FORWARD, use_deform=False))
    for side, _, s in SIDES:
        bones.append(dict(name=f"ik_foot_{s}", parent="ik_foot_root", head=j[f"{side}Foot"],
                          tail=j[f"{side}ToeBase"], ybot=f"{side}Foot", use_deform=False))
        bones.append(dict(name=f"ik_hand_{s}", parent="ik_hand_gun", head=j[f"{side}Hand"],
                          tail=j[f"{side}HandMiddle1"], ybot=f"{side}Hand", use_deform=False))
    return RigSpec(name="unreal", bones=[_to_spec(d) for d in bones], object_name="SK_Mannequin",
                   armature_name="SK_Mannequin", description="UE4 mannequin bone names on YBot's joints",
                   meta={"family": "unreal"}, **_humanoid_transform("cm"))


def generic_humanoid_spec() -> RigSpec:
    """Unity/VRM-style humanoid names (Hips, Spine, Chest, UpperArm.L, LowerLeg.R, Toes.L …), metres, identity."""
    j = ybot_joints()
    bones = [
        dict(name="Hips", parent=None, head=j["Hips"], tail=j["Spine"], radius=_radius_cm("Hips")),
        dict(name="Spine", parent="Hips", head=j["Spine"], tail=j["Spine1"], ybot="Spine", use_connect=True,
             radius=_radius_cm("Spine")),
        dict(name="Chest", parent="Spine", head=j["Spine1"], tail=j["Neck"], use_connect=True,
             radius=_radius_cm("Spine1")),
        dict(name="Neck", parent="Chest", head=j["Neck"], tail=j["Head"], use_connect=True, radius=4.4),
        dict(name="Head", parent="Neck", head=j["Head"], tail=j["HeadTop_End"], ybot="Head", use_connect=True,
             radius=_radius_cm("Head")),
    ]
    for side, s, _ in SIDES:
        bones += [
            dict(name=f"Shoulder.{s}", parent="Chest", head=j[f"{side}Shoulder"], tail=j[f"{side}Arm"],
                 ybot=f"{side}Shoulder", radius=_radius_cm(f"{side}Shoulder")),
            dict(name=f"UpperArm.{s}", parent=f"Shoulder.{s}", head=j[f"{side}Arm"], tail=j[f"{side}ForeArm"],
                 ybot=f"{side}Arm", use_connect=True, radius=_radius_cm(f"{side}Arm")),
            dict(name=f"LowerArm.{s}", parent=f"UpperArm.{s}", head=j[f"{side}ForeArm"], tail=j[f"{side}Hand"],
                 ybot=f"{side}ForeArm", use_connect=True, radius=_radius_cm(f"{side}ForeArm")),
            dict(name=f"Hand.{s}", parent=f"LowerArm.{s}", head=j[f"{side}Hand"], tail=j[f"{side}HandMiddle1"],
                 ybot=f"{side}Hand", use_connect=True, radius=_radius_cm(f"{side}Hand")),
            dict(name=f"UpperLeg.{s}", parent="Hips", head=j[f"{side}UpLeg"], tail=j[f"{side}Leg"],
                 ybot=f"{side}UpLeg", radius=_radius_cm(f"{side}UpLeg")),
            dict(name=f"LowerLeg.{s}", parent=f"UpperLeg.{s}", head=j[f"{side}Leg"], tail=j[f"{side}Foot"],
                 ybot=f"{side}Leg", use_connect=True, radius=_radius_cm(f"{side}Leg")),
            dict(name=f"Foot.{s}", parent=f"LowerLeg.{s}", head=j[f"{side}Foot"], tail=j[f"{side}ToeBase"],
                 ybot=f"{side}Foot", use_connect=True, radius=_radius_cm(f"{side}Foot")),
            dict(name=f"Toes.{s}", parent=f"Foot.{s}", head=j[f"{side}ToeBase"], tail=j[f"{side}Toe_End"],
                 ybot=f"{side}ToeBase", use_connect=True, radius=_radius_cm(f"{side}ToeBase")),
        ]
    return RigSpec(name="generic_humanoid", bones=[_to_spec(d) for d in bones], object_name="Humanoid",
                   armature_name="Humanoid", description="Unity/VRM-style humanoid names on YBot's joints",
                   meta={"family": "generic_humanoid"}, **_humanoid_transform("m"))


# --------------------------------------------------------------------------- non-humanoids (metres, Z up, facing -Y)

def _chain(names: list[str], parent: str | None, points: list, radii: list[float], *,
           align_z=(0.0, -1.0, 0.0), shape: str = "tube") -> list[BoneSpec]:
    """A connected chain of bones through ``points`` (len(names) + 1 points, metres)."""
    out = []
    for k, name in enumerate(names):
        out.append(BoneSpec(name, parent if k == 0 else names[k - 1], _tup(points[k]), _tup(points[k + 1]),
                            align_z=align_z, use_connect=k > 0, radius=radii[k], shape=shape))
    return out


def deer_spec() -> RigSpec:
    """Quadruped: pelvis-spine-chest, neck, head with antlers and ears, four 4-bone legs, two-bone tail (metres).

    Names follow ``presets/deer.json``: ``pelvis`` (root), ``thigh_hind.L`` > ``shin_hind.L`` >
    ``foot_hind.L`` > ``toe_hind.L`` (hoof), ``thigh_front.L`` …, ``neck`` > ``neck.001`` > ``head``.
    """
    up = (0.0, 0.0, 1.0)
    bones = _chain(["pelvis", "spine", "chest"], None,
                   [(0, 0.45, 1.00), (0, 0.15, 1.03), (0, -0.15, 1.05), (0, -0.40, 1.10)], [0.16, 0.17, 0.18],
                   align_z=up)
    bones += _chain(["neck", "neck.001", "head"], "chest",
                    [(0, -0.40, 1.10), (0, -0.52, 1.35), (0, -0.60, 1.58), (0, -0.85, 1.52)], [0.08, 0.07, 0.07])
    for s, x in (("L", 0.14), ("R", -0.14)):
        bones.append(BoneSpec(f"antler.{s}", "head", (x * 0.4, -0.66, 1.66), (x * 1.6, -0.58, 1.95),
                              align_z=(0, -1, 0), radius=0.015))
        bones.append(BoneSpec(f"ear.{s}", "head", (x * 0.5, -0.64, 1.62), (x * 1.4, -0.60, 1.70),
                              align_z=(0, 0, 1), radius=0.02, shape="panel"))
        bones += _chain([f"thigh_front.{s}", f"shin_front.{s}", f"foot_front.{s}", f"toe_front.{s}"],
                        "chest", [(x, -0.35, 1.00), (x, -0.32, 0.66), (x, -0.36, 0.32), (x, -0.35, 0.07),
                                  (x, -0.40, 0.0)], [0.06, 0.04, 0.03, 0.03])
        bones += _chain([f"thigh_hind.{s}", f"shin_hind.{s}", f"foot_hind.{s}", f"toe_hind.{s}"],
                        "pelvis", [(x, 0.40, 0.98), (x, 0.30, 0.64), (x, 0.46, 0.34), (x, 0.43, 0.07),
                                   (x, 0.38, 0.0)], [0.08, 0.05, 0.03, 0.03])
    bones += _chain(["tail", "tail.001"], "pelvis", [(0, 0.45, 1.00), (0, 0.58, 1.00), (0, 0.66, 0.92)],
                    [0.04, 0.03], align_z=up)
    return RigSpec(name="deer", bones=bones, object_name="Deer", armature_name="Deer",
                   description="quadruped deer, facing -Y, metres", meta={"family": "deer"})


def butterfly_spec() -> RigSpec:
    """Body (thorax ``body``, abdomen, head, antennae) and two wings per side as flat panels (metres).

    Names follow ``presets/butterfly.json``: ``body`` (root), fore wings ``wing.L``/``wing.R``; the hind
    wings ``wing_hind.L``/``.R`` are children of the fore wings, so they follow them.
    """
    up = (0.0, 0.0, 1.0)
    z = 1.0
    bones = [BoneSpec("body", None, (0, 0.02, z), (0, -0.03, z), align_z=up, radius=0.012)]
    bones += _chain(["abdomen", "abdomen.001"], "body", [(0, 0.02, z), (0, 0.06, z - 0.005), (0, 0.10, z - 0.01)],
                    [0.009, 0.006], align_z=up)
    bones.append(BoneSpec("head", "body", (0, -0.03, z), (0, -0.045, z + 0.003), align_z=up, use_connect=True,
                          radius=0.009))
    for s, sign in (("L", 1.0), ("R", -1.0)):
        bones.append(BoneSpec(f"antenna.{s}", "head", (sign * 0.003, -0.045, z + 0.004),
                              (sign * 0.02, -0.08, z + 0.02), align_z=up, radius=0.0015))
        bones.append(BoneSpec(f"wing.{s}", "body", (sign * 0.008, -0.015, z), (sign * 0.09, -0.05, z + 0.01),
                              align_z=up, radius=0.024, shape="panel"))
        bones.append(BoneSpec(f"wing_hind.{s}", f"wing.{s}", (sign * 0.008, 0.005, z),
                              (sign * 0.07, 0.05, z + 0.006), align_z=up, radius=0.018, shape="panel"))
    # Designed at insect size around z = 1; blown up to character size (1.8 m wingspan, body 1.2 m up).
    def grow(p):
        return (10.0 * p[0], 10.0 * p[1], 10.0 * (p[2] - z) + 1.2)

    bones = [replace(b, head=grow(b.head), tail=grow(b.tail), radius=10.0 * b.radius) for b in bones]
    return RigSpec(name="butterfly", bones=bones, object_name="Butterfly", armature_name="Butterfly",
                   description="butterfly: body/abdomen/head, fore and hind wing per side, metres",
                   meta={"family": "butterfly"})


def plant_spec() -> RigSpec:
    """A potted flower: ``root`` (pot), a five-bone ``stem`` chain (the "neck"), leaves, ``flower`` with petals.

    Names follow ``presets/plant.json``: ``stem``, ``stem.001`` … ``stem.004``, ``leaf.L``/``leaf.R``
    (upper pair, on ``stem.002``), ``leaf.001.L``/``.R`` (lower pair), ``flower``, ``petal.01`` … ``petal.05``.
    """
    fwd = (0.0, -1.0, 0.0)
    stem_pts = [(0, 0, 0.10), (0, 0.01, 0.28), (0, 0.0, 0.46), (0, -0.02, 0.64), (0, -0.03, 0.80), (0, -0.05, 0.94)]
    bones = [BoneSpec("root", None, (0, 0, 0), (0, 0, 0.10), align_z=fwd, radius=0.09)]
    bones += _chain([f"stem.{k:03d}" if k else "stem" for k in range(5)], "root", stem_pts,
                    [0.016, 0.014, 0.012, 0.011, 0.010], align_z=fwd)
    bones[1].use_connect = True
    for stem, z, name, sign in (("stem", 0.22, "leaf.001.L", 1), ("stem.001", 0.38, "leaf.001.R", -1),
                                ("stem.002", 0.55, "leaf.L", 1), ("stem.002", 0.60, "leaf.R", -1)):
        y = next(b for b in bones if b.name == stem).head[1]
        bones.append(BoneSpec(name, stem, (sign * 0.012, y, z), (sign * 0.16, y - 0.02, z + 0.08), align_z=(0, 0, 1),
                              radius=0.035, shape="panel"))
    top = np.array(stem_pts[-1])
    bones.append(BoneSpec("flower", "stem.004", _tup(top), _tup(top + [0, -0.02, 0.06]), align_z=fwd,
                          use_connect=True, radius=0.03))
    centre = top + [0, -0.02, 0.06]
    for k in range(5):
        a = 2 * math.pi * k / 5
        d = np.array([math.cos(a), math.sin(a), 0.25])
        bones.append(BoneSpec(f"petal.{k + 1:02d}", "flower", _tup(centre + 0.02 * d), _tup(centre + 0.11 * d),
                              align_z=(0, 0, 1), radius=0.03, shape="panel"))
    return RigSpec(name="plant", bones=bones, object_name="Plant", armature_name="Plant",
                   description="plant: stem chain (the 'neck'), leaves, flower head with petals, metres",
                   meta={"family": "plant"})


# --------------------------------------------------------------------------- registry

MIXAMO_END_BONES = ("HeadTop_End", "LeftToe_End", "RightToe_End") + tuple(
    f"{side}Hand{finger}4" for side in ("Left", "Right") for finger in ("Thumb", "Index", "Middle", "Ring", "Pinky"))

FIXTURES = {
    "mixamo": lambda: mixamo_spec(),
    "mixamo_short": lambda: mixamo_spec(proportions="short", name="mixamo_short"),
    "mixamo_tall": lambda: mixamo_spec(proportions="tall", name="mixamo_tall"),
    "mixamo_long_arms": lambda: mixamo_spec(proportions="long_arms", name="mixamo_long_arms"),
    "mixamo_prefix1": lambda: mixamo_spec("mixamorig1:", name="mixamo_prefix1"),
    "mixamo_prefix9": lambda: mixamo_spec("mixamorig9:", name="mixamo_prefix9"),
    "mixamo_noprefix": lambda: mixamo_spec("", name="mixamo_noprefix"),
    "mixamo_underscore": lambda: mixamo_spec("mixamorig_", name="mixamo_underscore"),
    "mixamo_nocolon": lambda: mixamo_spec("mixamorig", name="mixamo_nocolon"),
    "mixamo_partial_prefix": lambda: mixamo_spec(unprefixed=MIXAMO_END_BONES + ("Neck",),
                                                 name="mixamo_partial_prefix"),
    "mixamo_gltf": lambda: mixamo_spec(style="gltf", name="mixamo_gltf"),
    "mixamo_eyes": lambda: mixamo_spec(eyes=True, style="gltf", name="mixamo_eyes"),
    "mixamo_rolled": lambda: mixamo_spec(roll_seed=20190613, name="mixamo_rolled"),
    "rigify": rigify_spec,
    "rigify_metarig": rigify_metarig_spec,
    "unreal": unreal_spec,
    "generic_humanoid": generic_humanoid_spec,
    "deer": deer_spec,
    "butterfly": butterfly_spec,
    "plant": plant_spec,
}


# The fixtures written as committed .blend files by default; the prefix/eyes variants are made on demand.
SAVED_FIXTURES = ("mixamo", "mixamo_short", "mixamo_tall", "mixamo_long_arms", "mixamo_gltf", "rigify",
                  "rigify_metarig", "unreal", "generic_humanoid", "deer", "butterfly", "plant")


def fixture_spec(name: str) -> RigSpec:
    """The spec of fixture ``name``; raises KeyError naming the choices."""
    try:
        factory = FIXTURES[name]
    except KeyError:
        raise KeyError(f"no fixture {name!r}; choose from {', '.join(FIXTURES)}") from None
    return factory()
