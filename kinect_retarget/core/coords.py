"""Sensor camera space to Blender world (docs/DESIGN.md#coordinates): axes, floor and tilt removal, mirror.

Kinect camera space: metres, right-handed, +Y up, +Z from the sensor into the
room, +X toward the sensor's own left. Blender world: metres, Z up, a performer
facing the sensor becomes a character facing −Y. The axis change
``(x_b, y_b, z_b) = (−x_k, z_k, y_k)`` is a proper rotation (det +1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .skeleton import CANONICAL, NUM_JOINTS, J, MIRROR, TRACKED

# Rows map camera (x, y, z) to Blender (x, y, z).
CAMERA_TO_BLENDER = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

FOOT_JOINTS = (J["FootLeft"], J["FootRight"], J["AnkleLeft"], J["AnkleRight"])
FOOT_BELOW_PELVIS = 0.4
"""A foot or ankle is floor evidence only this far (metres, camera up) or more below its frame's pelvis:
legs the sensor folds up (a performer too close, legs occluded) put 'tracked' feet near the pelvis."""
MIN_FOOT_SHARE = 0.1
"""Tracked feet are used alone when this share of the frames (at least 5) has one; else inferred ones too."""


def wrap_deg(angle):
    """Angles (degrees) wrapped onto [−180, 180); a Python float stays a float, arrays stay arrays."""
    if isinstance(angle, (float, int)):
        return (angle + 180.0) % 360.0 - 180.0
    return (np.asarray(angle, dtype=np.float64) + 180.0) % 360.0 - 180.0


def unwrap_deg(angle) -> np.ndarray:
    """Angles (degrees) along the last axis made continuous (no ±360° jumps)."""
    return np.degrees(np.unwrap(np.radians(angle)))


def line_yaw_deg(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Yaw (degrees, Blender world) of a body whose left→right joint line is ``right − left``; shapes ``(..., 3)``.

    docs/DESIGN.md#yaw: 0 when the left joint is at +X of the right one
    (facing −Y), +90 when it is at +Y (turned to the performer's left), in
    (−180, 180]; NaN where a joint is missing.
    """
    d = np.asarray(left, dtype=np.float64) - np.asarray(right, dtype=np.float64)
    return np.degrees(np.arctan2(d[..., 1], d[..., 0]))


def azure_to_kinect_camera(positions_mm: np.ndarray) -> np.ndarray:
    """k4abt camera space (mm, +X right, +Y down, +Z forward) to Kinect camera space (m).

    Two axes flip together, ``(−x, −y, z) / 1000``: flipping one alone would mirror the body.
    """
    p = np.asarray(positions_mm, dtype=np.float64) / 1000.0
    return p * np.array([-1.0, -1.0, 1.0])


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The 3×3 rotation taking unit vector ``a`` onto unit vector ``b`` (minimal arc)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-12:
        raise ConfigError("floor normal points down; expected the plane's normal toward the ceiling")
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


@dataclass(frozen=True)
class CameraPose:
    """How camera-space points become Blender world points: ``world = R @ p + offset``.

    ``rotation (3, 3)`` includes the axis change and the sensor tilt; ``offset (3,)``
    puts the floor at z = 0.
    """

    rotation: np.ndarray
    offset: np.ndarray
    mirror: bool = False

    def apply(self, positions: np.ndarray, states: np.ndarray | None = None):
        """Camera-space canonical positions ``(..., 25, 3)`` to world; mirror swaps labels too.

        Returns positions, or ``(positions, states)`` when states are given.
        """
        p = np.asarray(positions, dtype=np.float64)
        if self.is_identity:
            p = p.copy()  # a take already in world: leave every coordinate as it is (NaN stays per axis)
        else:
            p = p @ self.rotation.T + self.offset
        if self.mirror:
            p = p * np.array([-1.0, 1.0, 1.0])
            p = p[..., MIRROR, :]
            if states is not None:
                states = np.asarray(states)[..., MIRROR]
        return p if states is None else (p, states)

    def world_yaw_deg(self, yaw_deg):
        """A yaw the sensor saw (degrees, docs/DESIGN.md#yaw of a horizontal line as projected on the camera's
        own X–Z plane, such as ``Body.face_yaw``) as a world yaw: the world-horizontal direction whose
        projection that is, so a tilted sensor's foreshortening is undone; a mirror (x negated, left and
        right swapped) turns it the other way. NaN stays NaN; arrays broadcast."""
        a = np.radians(np.asarray(yaw_deg, dtype=np.float64))
        if not self.is_identity:
            seen = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=-1) @ CAMERA_TO_BLENDER  # camera axes
            normal = np.cross(seen, [0.0, 1.0, 0.0])  # of the plane of camera directions with that projection
            d = np.cross(normal, self.rotation.T @ np.array([0.0, 0.0, 1.0]))  # ... meeting the world horizontal
            d = np.where((np.sum(d * seen, axis=-1) < 0.0)[..., None], -d, d) @ self.rotation.T
            a = np.arctan2(d[..., 1], d[..., 0])
        out = np.degrees(-a if self.mirror else a)
        return float(out) if np.ndim(out) == 0 else out

    @property
    def is_identity(self) -> bool:
        return not np.any(self.offset) and np.array_equal(self.rotation, np.eye(3))

    def as_matrix(self) -> np.ndarray:
        """4×4 homogeneous matrix camera → world (without the mirror relabel)."""
        m = np.eye(4)
        m[:3, :3] = self.rotation
        m[:3, 3] = self.offset
        if self.mirror:
            m[0] *= -1.0
        return m


def pose_from_floor(floor: tuple[float, float, float, float], *, mirror: bool = False) -> CameraPose:
    """Camera pose from a floor plane ``a·x + b·y + c·z + d = 0`` in camera space (Kinect's FloorClipPlane).

    ``(a, b, c)`` is the floor's up normal and ``d`` the sensor height above it.
    """
    a, b, c, d = (float(v) for v in floor)
    n = np.array([a, b, c])
    norm = np.linalg.norm(n)
    if not np.isfinite(norm) or norm < 1e-6:
        raise ConfigError(f"floor plane {floor} has no usable normal")
    n, d = n / norm, d / norm
    tilt = _rotation_between(n, np.array([0.0, 1.0, 0.0]))  # camera → level camera
    rot = CAMERA_TO_BLENDER @ tilt
    # A point on the floor, -d·n, must land at z = 0.
    z_floor = (rot @ (-d * n))[2]
    return CameraPose(rot, np.array([0.0, 0.0, -z_floor]), mirror)


def estimate_pose_from_feet(
    positions: np.ndarray,
    states: np.ndarray | None = None,
    *,
    mirror: bool = False,
    min_depth_span: float = 0.6,
) -> CameraPose:
    """Camera pose estimated from where the feet are over a stretch of frames.

    ``positions (F, 25, 3)`` canonical camera-space joints. The floor height is
    the 5th percentile of the feet's heights: the feet and ankles at least ``FOOT_BELOW_PELVIS`` below
    their frame's pelvis, the tracked ones when ``MIN_FOOT_SHARE`` of the frames has one, else the
    inferred ones too; when the feet cover at
    least ``min_depth_span`` metres of depth the tilt is fitted too (a line
    through the lowest foot per depth bin), otherwise the sensor is taken as level.
    """
    p = np.asarray(positions, dtype=np.float64)
    foot = p[:, FOOT_JOINTS, :]
    with np.errstate(invalid="ignore"):
        ok = np.isfinite(foot).all(-1) & ((p[:, J["SpineBase"], 1][:, None] - foot[..., 1]) >= FOOT_BELOW_PELVIS)
    if states is not None:
        st = np.asarray(states)[:, FOOT_JOINTS]
        tracked = ok & (st == TRACKED)
        ok = tracked if tracked.any(-1).sum() >= max(5, MIN_FOOT_SHARE * len(p)) else ok & (st >= 1)
    feet = foot[ok]
    if len(feet) == 0:
        # No feet at all: a seated or cropped performer. Put the pelvis 0.95 m up.
        pelvis = p[:, J["SpineBase"], :]
        pelvis = pelvis[np.isfinite(pelvis).all(axis=1)]
        if len(pelvis) == 0:
            return CameraPose(CAMERA_TO_BLENDER.copy(), np.zeros(3), mirror)
        height = float(np.median(pelvis[:, 1])) - 0.95
        return CameraPose(CAMERA_TO_BLENDER.copy(), np.array([0.0, 0.0, -height]), mirror)
    slope = 0.0
    z = feet[:, 2]
    if np.ptp(z) >= min_depth_span:
        bins = np.linspace(z.min(), z.max(), 7)
        zs, ys = [], []
        for lo, hi in zip(bins[:-1], bins[1:]):
            m = (z >= lo) & (z <= hi)
            if m.sum() >= 3:
                zs.append(np.median(z[m]))
                ys.append(np.percentile(feet[m, 1], 5))
        if len(zs) >= 3:
            slope = float(np.polyfit(zs, ys, 1)[0])
    n = np.array([0.0, 1.0, -slope])
    n /= np.linalg.norm(n)
    tilt = _rotation_between(n, np.array([0.0, 1.0, 0.0]))
    rot = CAMERA_TO_BLENDER @ tilt
    heights = (feet @ rot.T)[:, 2]
    # Ankles sit above the floor; the foot joints are close to it. Use the feet's low percentile.
    return CameraPose(rot, np.array([0.0, 0.0, -float(np.percentile(heights, 5))]), mirror)


def default_pose(*, sensor_height: float = 0.8, tilt_deg: float = 0.0, mirror: bool = False) -> CameraPose:
    """Camera pose from a known sensor height (m) and downward tilt (degrees)."""
    t = np.radians(tilt_deg)
    # Pitched down by t, the camera's +Z axis is (0, -sin t, cos t) in a level frame,
    # so world up seen from the camera is (0, cos t, -sin t).
    floor = (0.0, np.cos(t), -np.sin(t), sensor_height)
    return pose_from_floor(floor, mirror=mirror)


def camera_pose_for(header, positions: np.ndarray | None = None, states: np.ndarray | None = None, *,
                    mirror: bool = False) -> CameraPose:
    """The one camera → world policy for a take (docs/DESIGN.md#camera-pose), first that applies:

    1. a take already in Blender world: the identity;
    2. the header's floor plane (``pose_from_floor``);
    3. the header's sensor height (and tilt, degrees): ``default_pose``;
    4. the feet of ``positions (..., 25, 3)`` canonical camera-space joints
       (``estimate_pose_from_feet``; frames without a pelvis are left out);
    5. nothing to go on (a live take before its first frame): a level sensor at 0.8 m.
    """
    if header.space == "blender_world":
        return CameraPose(np.eye(3), np.zeros(3), mirror)
    if header.floor is not None:
        return pose_from_floor(header.floor, mirror=mirror)
    sensor = header.sensor or {}
    height = sensor.get("height")
    tilt = sensor.get("tilt_deg", 0.0)
    tilt = float(tilt) if isinstance(tilt, (int, float)) else 0.0
    if isinstance(height, (int, float)):
        return default_pose(sensor_height=float(height), tilt_deg=tilt, mirror=mirror)
    if positions is not None:
        p = np.asarray(positions, dtype=np.float64).reshape(-1, NUM_JOINTS, 3)
        s = None if states is None else np.asarray(states).reshape(-1, NUM_JOINTS)
        ok = np.isfinite(p[:, 0]).all(-1)
        if ok.any():
            return estimate_pose_from_feet(p[ok], None if s is None else s[ok], mirror=mirror)
    return default_pose(tilt_deg=tilt, mirror=mirror)


def take_camera_pose(take, body_ids=None, *, mirror: bool = False) -> CameraPose:
    """``camera_pose_for`` a whole take: the feet of the bodies ``body_ids`` (default: all of them)."""
    h = take.header
    if h.space == "blender_world" or h.floor is not None or isinstance((h.sensor or {}).get("height"), (int, float)):
        return camera_pose_for(h, mirror=mirror)
    ids = take.body_ids if body_ids is None else list(body_ids)
    if not ids:
        return camera_pose_for(h, mirror=mirror)
    arrays = [take.arrays(b)[1:] for b in ids]
    return camera_pose_for(h, np.concatenate([p for p, _ in arrays]), np.concatenate([s for _, s in arrays]),
                           mirror=mirror)


__all__ = [
    "CAMERA_TO_BLENDER", "CameraPose", "azure_to_kinect_camera", "pose_from_floor",
    "estimate_pose_from_feet", "default_pose", "CANONICAL", "camera_pose_for", "take_camera_pose",
    "wrap_deg", "unwrap_deg", "line_yaw_deg",
]
