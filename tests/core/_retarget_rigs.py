"""Test helpers for the retarget tests: the measured YBot rest skeleton as RestData, posed bodies, angles.

Not a test module (no ``test_`` prefix); imported by tests/core/test_retarget*.py and test_rootmotion*.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from kinect_retarget.core.quat import quat_from_axis_angle
from kinect_retarget.core.retarget import forward_kinematics
from kinect_retarget.core.rig import RestData
from kinect_retarget.core.skeleton import J, NUM_JOINTS

REPO = Path(__file__).resolve().parents[2]
YBOT_JSON = REPO / "test_blend" / "data" / "ybot_rest.json"

# Which YBot bone head stands for each Kinect joint (HandLeft: halfway to the knuckles, filled below).
JOINT_AT_BONE = {
    "SpineBase": "Hips", "SpineMid": "Spine1", "SpineShoulder": "Neck", "Neck": "Head", "Head": "HeadTop_End",
    "ShoulderLeft": "LeftArm", "ElbowLeft": "LeftForeArm", "WristLeft": "LeftHand", "HandTipLeft": "LeftHandMiddle1",
    "ThumbLeft": "LeftHandThumb4", "ShoulderRight": "RightArm", "ElbowRight": "RightForeArm",
    "WristRight": "RightHand", "HandTipRight": "RightHandMiddle1", "ThumbRight": "RightHandThumb4",
    "HipLeft": "LeftUpLeg", "KneeLeft": "LeftLeg", "AnkleLeft": "LeftFoot", "FootLeft": "LeftToeBase",
    "HipRight": "RightUpLeg", "KneeRight": "RightLeg", "AnkleRight": "RightFoot", "FootRight": "RightToeBase",
}


def ybot_rest(prefix: str = "mixamorig:", object_matrix: np.ndarray | None = None, roll_deg: float = 0.0) -> RestData:
    """YBot's measured rest skeleton (cm, FBX object transform) with another prefix, object matrix or extra roll.

    ``roll_deg`` rolls every bone's rest frame about its own Y axis (its head and tail stay put).
    """
    d = json.loads(YBOT_JSON.read_text(encoding="utf-8"))
    names = [b["name"].split(":", 1)[-1] for b in d["bones"]]
    parents = [names.index(b["parent"].split(":", 1)[-1]) if b["parent"] else -1 for b in d["bones"]]
    mats = np.array([b["matrix_local"] for b in d["bones"]], dtype=np.float64)
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        roll = np.array([[c, 0, s, 0], [0, 1, 0, 0], [-s, 0, c, 0], [0, 0, 0, 1.0]])
        mats = mats @ roll
    tails = np.array([b["tail"] for b in d["bones"]], dtype=np.float64)
    obj = np.array(d["object"]["matrix_world"]) if object_matrix is None else np.asarray(object_matrix, float)
    return RestData([prefix + n for n in names], parents, mats, tails, obj, name="YBot")


def world_heads(rest: RestData, local: np.ndarray, root_loc: np.ndarray | None = None) -> np.ndarray:
    """Posed bone heads in world metres ``(..., B, 3)`` from local quaternions ``(..., B, 4)``."""
    pose = forward_kinematics(rest, local, root_loc, 0 if root_loc is not None else None)
    h = pose[..., :3, 3]
    return h @ rest.object_matrix[:3, :3].T + rest.object_matrix[:3, 3]


def rest_body(rig) -> np.ndarray:
    """Canonical Kinect joints ``(25, 3)`` world metres at a bound rig's rest pose (``rig.rest`` bone heads)."""
    local = np.zeros((len(rig.rest.bone_names), 4))
    local[:, 0] = 1.0
    return body_from_heads(rig.rest, world_heads(rig.rest, local))


def body_from_heads(rest: RestData, heads: np.ndarray) -> np.ndarray:
    """Canonical Kinect joints ``(..., 25, 3)`` placed at YBot bone heads ``(..., B, 3)``."""
    prefix = rest.bone_names[0][: -len("Hips")]
    out = np.full(heads.shape[:-2] + (NUM_JOINTS, 3), np.nan)
    for joint, bone in JOINT_AT_BONE.items():
        out[..., J[joint], :] = heads[..., rest.index(prefix + bone), :]
    for side in ("Left", "Right"):
        out[..., J["Hand" + side], :] = 0.5 * (heads[..., rest.index(f"{prefix}{side}Hand"), :]
                                               + heads[..., rest.index(f"{prefix}{side}HandMiddle1"), :])
    return out


def random_local(rng: np.random.Generator, shape: tuple[int, ...], max_angle: float = 0.9) -> np.ndarray:
    """Random local rotations ``shape + (4,)`` up to ``max_angle`` radians."""
    axis = rng.normal(size=shape + (3,))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    return quat_from_axis_angle(axis, rng.uniform(0.0, max_angle, size=shape))


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle between vectors ``(..., 3)`` in degrees (atan2 form, exact near 0 and 180)."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), (a * b).sum(-1)))


def perpendicular_part(v: np.ndarray, axis: np.ndarray) -> np.ndarray:
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    return v - (v * axis).sum(-1, keepdims=True) * axis
