"""Root motion (docs/DESIGN.md#root-motion, paper Eq. 9–10 corrected): where the character's root bone goes each frame.

The root (the preset's ``root_bone``, Mixamo ``Hips``) follows the pelvis
displacement scaled by ``σ = character hip height / performer hip height``.
Its height comes from foot contact: while the lowest foot is planted the
pelvis height is measured from that foot, so a squat lowers the hips and
leaves the feet on the floor; once both feet are higher than the standing
foot height plus a margin (a jump) the height is measured from the standing
floor, so the whole body rises. Per-axis locks keep the root in place. The
result is the root bone's ``location`` in its own rest frame, in the
armature's units (centimetres on a 0.01-scale FBX import).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError, RigError
from .retarget import forward_kinematics
from .rig import RestData
from .skeleton import J, NUM_JOINTS

PELVIS = J["SpineBase"]
ANKLES = (J["AnkleLeft"], J["AnkleRight"])
DEFAULT_ANKLE_HEIGHT = 0.08
"""Standing ankle-joint height above the floor (metres) assumed until a performer is measured."""


@dataclass(frozen=True)
class RootMotionSettings:
    """``scale``: σ by hand (None: from hip heights). ``lock_x/y/z``: keep the rest position on that
    world axis. ``foot_contact``: height from the planted foot (else from the standing floor only).
    ``contact_margin`` metres: a foot this much above its standing height still counts as planted.
    ``hip_height`` metres: the performer's hip height by hand (None: measured from the take)."""

    scale: float | None = None
    lock_x: bool = False
    lock_y: bool = False
    lock_z: bool = False
    foot_contact: bool = True
    contact_margin: float = 0.05
    hip_height: float | None = None

    def __post_init__(self):
        if self.scale is not None and not (np.isfinite(self.scale) and self.scale > 0):
            raise ConfigError(f"root motion scale must be a positive number, got {self.scale!r}")
        if self.hip_height is not None and not (np.isfinite(self.hip_height) and self.hip_height > 0.2):
            raise ConfigError(f"performer hip height must be more than 0.2 m, got {self.hip_height!r}")
        if not (0.0 <= self.contact_margin < 0.5):
            raise ConfigError(f"contact margin must be in [0, 0.5) m, got {self.contact_margin!r}")


@dataclass(frozen=True)
class RootRig:
    """The root bone of a rig at rest, in world metres and armature space.

    ``index`` of the root bone; ``head_world (3,)``; ``ankle_z`` world height
    of the foot bones' heads (the character's ankles; 0 when the preset has no
    feet); ``hip_height`` = head z − ankle z (metres); ``rest_matrix (4, 4)``
    armature space; ``object_matrix (4, 4)``.
    """

    index: int
    name: str
    head_world: np.ndarray
    ankle_z: float
    hip_height: float
    rest_matrix: np.ndarray
    object_matrix: np.ndarray

    @property
    def inverse_object_matrix(self) -> np.ndarray:
        inv = self.__dict__.get("_inverse")
        if inv is None:
            inv = np.linalg.inv(self.object_matrix)
            object.__setattr__(self, "_inverse", inv)
        return inv

    @classmethod
    def from_rest(cls, rest: RestData, root_bone: str, foot_bones: tuple[str, ...] = ()) -> "RootRig":
        if root_bone not in rest.bone_names:
            raise RigError(f"root bone {root_bone!r} is not in armature {rest.name!r}")
        i = rest.index(root_bone)
        heads = rest.world_heads()
        feet = [rest.index(b) for b in foot_bones if b in rest.bone_names]
        ankle_z = float(np.mean(heads[feet, 2])) if feet else 0.0
        hip = float(heads[i, 2] - ankle_z)
        if hip <= 1e-6:
            raise RigError(f"root bone {root_bone!r} of {rest.name!r} is not above its feet; cannot scale root motion")
        return cls(i, root_bone, heads[i].copy(), ankle_z, hip, rest.rest_matrices[i].copy(),
                   rest.object_matrix.copy())


class FootGround:
    """The character's own feet on the floor: the root height corrected by forward kinematics of the legs.

    The root height from the performer (pelvis above the planted ankle, × σ) puts the character's feet
    on the floor only when its legs are the performer's legs scaled by σ, and they are not: other
    proportions, a knee the sensor reads straighter than it is. So, with the retargeted rotations of
    a frame, the feet (the preset's foot bones and every bone below them) are posed by numpy FK under
    the root's target, and where the lowest foot point would be under its rest height (under the
    floor) the root rises by the difference. It never pulls the root down: legs the sensor folds
    (ankles pulled up towards the pelvis) would drag a standing character into a crouch; feet above
    the floor are IK's to plant.
    """

    def __init__(self, retarget_rig, root: RootRig):
        rest = retarget_rig.rest
        preset = retarget_rig.preset
        feet = rest.below([retarget_rig.bone_map.get(b, b) for b in preset.foot_bones.values()])
        self.enabled = bool(feet)
        keep: set[int] = set()
        for b in feet + [root.index]:
            while b >= 0 and b not in keep:
                keep.add(b)
                b = int(rest.parents[b])
        self.bones = np.array(sorted(keep), dtype=np.intp)
        position = {int(b): k for k, b in enumerate(self.bones)}
        self.rest = RestData([rest.bone_names[b] for b in self.bones],
                             [position.get(int(rest.parents[b]), -1) for b in self.bones],
                             rest.rest_matrices[self.bones], rest.tails[self.bones], rest.object_matrix, rest.name)
        self.root = position[root.index]
        self.feet = np.array([position[b] for b in feet], dtype=np.intp)
        self.rest_low = float(rest.world_heads()[feet, 2].min()) if feet else 0.0

    def lowest(self, quats: np.ndarray, locations: np.ndarray) -> np.ndarray:
        """World height ``(F,)`` of the lowest foot point for local ``quats (F, B, 4)`` and root ``locations (F, 3)``."""
        pose = forward_kinematics(self.rest, np.asarray(quats)[:, self.bones], locations, self.root)
        z = pose[:, self.feet][..., :3, 3] @ self.rest.object_matrix[2, :3] + self.rest.object_matrix[2, 3]
        return z.min(axis=-1)


def root_rig_for(retarget_rig) -> RootRig | None:
    """The ``RootRig`` of a ``core.retarget.RetargetRig`` (None when its preset names no root bone)."""
    preset = retarget_rig.preset
    if not preset.root_bone:
        return None
    name = retarget_rig.bone_map.get(preset.root_bone, preset.root_bone)
    feet = tuple(retarget_rig.bone_map.get(b, b) for b in preset.foot_bones.values())
    return RootRig.from_rest(retarget_rig.rest, name, feet)


def _lowest_ankle(joints: np.ndarray, usable: np.ndarray) -> np.ndarray:
    z = np.where(usable[..., ANKLES], joints[..., ANKLES, 2], np.inf)
    low = z.min(axis=-1)
    return np.where(np.isfinite(low), low, np.nan)


def measure_performer(joints: np.ndarray, states: np.ndarray | None = None, *, min_state: int = 1
                      ) -> tuple[float, float]:
    """``(hip_height, standing_ankle_z)`` metres of a performer from frames ``(F, 25, 3)`` in Blender world.

    Hip height is the median of pelvis − lowest ankle (a take is mostly
    standing, squats and jumps are the exception); the standing ankle height
    is the 10th percentile of the lowest ankle. ``ConfigError`` when no frame has a
    pelvis and an ankle.
    """
    joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
    usable = np.isfinite(joints).all(-1)
    if states is not None:
        usable &= np.asarray(states).reshape(-1, NUM_JOINTS) >= min_state
    low = _lowest_ankle(joints, usable)
    ok = usable[:, PELVIS] & np.isfinite(low)
    if not ok.any():
        raise ConfigError("root motion: no frame shows both the pelvis (SpineBase) and an ankle; "
                          "set the performer's hip height by hand or use --no-root")
    height = joints[ok, PELVIS, 2] - low[ok]
    return float(np.median(height)), float(np.percentile(low[ok], 10))


class RootMotion:
    """Root-bone locations for one performer on one rig.

    ``calibrate(joints, states)`` measures the performer (or give
    ``settings.hip_height``); ``locations(joints, states)`` then maps frames
    ``(F, 25, 3)`` (Blender world) to the root bone's ``location (F, 3)``.
    """

    def __init__(self, root: RootRig, settings: RootMotionSettings | None = None, ground: FootGround | None = None):
        self.root = root
        self.ground = ground if ground is not None and ground.enabled else None
        self.settings = settings or RootMotionSettings()
        self.performer_hip_height: float | None = self.settings.hip_height
        self.standing_ankle_z: float = DEFAULT_ANKLE_HEIGHT
        self.origin: np.ndarray | None = None
        self._last: np.ndarray | None = None

    @property
    def sigma(self) -> float:
        """σ = character hip height / performer hip height (or the setting)."""
        if self.settings.scale is not None:
            return float(self.settings.scale)
        if self.performer_hip_height is None:
            raise ConfigError("root motion is not calibrated: call calibrate() or set the performer's hip height")
        return self.root.hip_height / self.performer_hip_height

    def calibrate(self, joints: np.ndarray, states: np.ndarray | None = None, *,
                  origin: np.ndarray | None = None) -> None:
        """Measure hip height and standing ankle height from frames ``(F, 25, 3)``; set the origin.

        ``origin (3,)`` world point whose displacement is zero (default: the
        first usable pelvis); several performers sharing one origin keep
        their spacing.
        """
        hip, ankle = measure_performer(joints, states)
        if self.settings.hip_height is None:
            self.performer_hip_height = hip
        self.standing_ankle_z = ankle
        if origin is not None:
            self.origin = np.asarray(origin, dtype=np.float64)
        else:
            p = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)[:, PELVIS]
            ok = np.isfinite(p).all(-1)
            if states is not None:
                ok &= np.asarray(states).reshape(-1, NUM_JOINTS)[:, PELVIS] > 0
            self.origin = p[np.argmax(ok)].copy() if ok.any() else np.zeros(3)

    def world_targets(self, joints: np.ndarray, states: np.ndarray | None = None) -> np.ndarray:
        """The root bone head's world position ``(F, 3)`` metres; NaN where the pelvis is unusable."""
        s = self.settings
        joints = np.asarray(joints, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
        usable = np.isfinite(joints).all(-1)
        if states is not None:
            usable &= np.asarray(states).reshape(-1, NUM_JOINTS) >= 1
        if self.origin is None:
            self.calibrate(joints, states)
        sigma = self.sigma
        f0 = self.standing_ankle_z
        pelvis = joints[:, PELVIS]
        low = _lowest_ankle(joints, usable)
        low = np.where(np.isfinite(low), low, f0)  # no ankle in view: take the feet as planted
        ground = f0 + np.minimum(low - f0, s.contact_margin) if s.foot_contact else np.full(len(low), f0)
        out = np.empty((len(joints), 3))
        out[:, :2] = self.root.head_world[:2] + sigma * (pelvis[:, :2] - self.origin[:2])
        out[:, 2] = self.root.ankle_z + sigma * (pelvis[:, 2] - ground)
        for axis, locked in enumerate((s.lock_x, s.lock_y, s.lock_z)):
            if locked:
                out[:, axis] = self.root.head_world[axis]
        out[~usable[:, PELVIS]] = np.nan
        return out

    def locations(self, joints: np.ndarray, states: np.ndarray | None = None, quats: np.ndarray | None = None
                  ) -> np.ndarray:
        """The root bone's pose ``location (F, 3)`` (its rest frame, armature units); lost pelvis holds.

        With the frames' retarget ``quats (F, B, 4)`` and a ``FootGround``, the root rises where the
        character's own feet would go under the floor (``FootGround``)."""
        world = self.world_targets(joints, states)
        if quats is not None and self.ground is not None:
            world = self._grounded(world, quats)
        return self.locations_from_world(world)

    def _grounded(self, world: np.ndarray, quats: np.ndarray) -> np.ndarray:
        ok = np.isfinite(world).all(-1)
        if not ok.any():
            return world
        inv_obj = self.root.inverse_object_matrix
        rest = self.root.rest_matrix
        loc = ((world[ok] @ inv_obj[:3, :3].T + inv_obj[:3, 3]) - rest[:3, 3]) @ rest[:3, :3]
        gap = self.ground.rest_low - self.ground.lowest(np.asarray(quats)[ok], loc)  # > 0: a foot under the floor
        lift = np.maximum(gap, 0.0)
        out = world.copy()
        out[ok, 2] += lift
        return out

    def locations_from_world(self, world: np.ndarray) -> np.ndarray:
        """World head positions ``(F, 3)`` → bone-local locations ``(F, 3)``; NaN rows hold the last value."""
        inv_obj = self.root.inverse_object_matrix
        arm = world @ inv_obj[:3, :3].T + inv_obj[:3, 3]
        rest = self.root.rest_matrix
        loc = (arm - rest[:3, 3]) @ rest[:3, :3]  # R_rest^T · (target − rest head), row vectors
        ok = np.isfinite(loc).all(-1)
        if not ok.all():
            idx = np.maximum.accumulate(np.where(ok, np.arange(len(loc)), -1))
            start = np.zeros(3) if self._last is None else self._last
            loc = np.where((idx >= 0)[:, None], loc[np.maximum(idx, 0)], start)
        if len(loc):
            self._last = loc[-1].copy()
        return loc


__all__ = ["RootMotionSettings", "RootRig", "RootMotion", "FootGround", "root_rig_for", "measure_performer"]
