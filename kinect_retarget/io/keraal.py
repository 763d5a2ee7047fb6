"""KERAAL dataset text files: the Kinect v2 skeleton (a ``Take``) and the Vicon targets (arrays by segment).

Both are whitespace-separated, one frame per line, no header, no timestamps
(KERAAL ``readme_files_format.txt``):

* **Kinect** ``G3-Kinect-*.txt``: 175 values, the 25 Kinect v2 joints in SDK
  order, each ``x y z qx qy qz qw`` (camera space, metres; the quaternion is
  scalar-last and becomes w-x-y-z here; leaf joints are all zeros, read as no
  orientation). There are no tracking states: a joint is tracked unless its
  position is exactly (0, 0, 0), which is read as lost (state 0). 30 fps.
* **Vicon** ``G3-Vicon-*.txt``: 119 values, 17 ART rigid-body targets in
  ``VICON_SEGMENTS`` order, each ``x y z qx qy qz qw`` in millimetres in the
  Vicon room frame; read as metres. Nominally 60 fps: the files carry no
  clock, and the three sample pairs have 1.98–2.02 Vicon frames per Kinect
  frame. The streams are not frame-aligned: align them in time first.

Vicon axes, measured on the three sample takes (the files do not say):
+Z is up (feet targets at 0.12 m, head at 1.2–1.3 m), +Y points to the
performer's left (every Left target has larger y than its Right twin) and +X
is where the performer faces (chest and tibia targets are ahead of the
shoulder-blade and hip targets in x); a right-handed frame. The Hips and
Chest targets' own axes are: local +X down, +Y to the performer's left,
local +Z forward (within about 10 degrees in frame 0 of all three takes).
``ViconRecording.yaw_deg`` uses that local +Z as the facing direction.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.coords import line_yaw_deg, unwrap_deg
from ..core.skeleton import KINECT_V2, NOT_TRACKED, NUM_JOINTS, TRACKED, Body, Frame, Take, TakeHeader
from ..errors import ConfigError, FormatError
from ._text import check_fps, numbered_lines, parse_floats, quaternions_or_nan, read_text

KINECT_WHAT = "KERAAL Kinect text"
VICON_WHAT = "KERAAL Vicon text"
KINECT_FPS = 30.0
VICON_FPS = 60.0
VALUES_PER_ITEM = 7  # x y z qx qy qz qw
KINECT_COLUMNS = NUM_JOINTS * VALUES_PER_ITEM
BODY_ID = "0"

VICON_SEGMENTS = (
    "RightForearm", "LeftForearm", "RightArm", "LeftArm", "Chest",
    "RightThigh", "LeftThigh", "RightShoulder", "LeftShoulder",
    "RightHand", "LeftHand", "RightFoot", "LeftFoot", "Hips", "Head",
    "RightTibia", "LeftTibia",
)
"""The 17 Vicon targets in file order (KERAAL's names without spaces)."""
VICON_COLUMNS = len(VICON_SEGMENTS) * VALUES_PER_ITEM

VICON_TO_BLENDER = np.array([[0.0, 1.0, 0.0],
                             [-1.0, 0.0, 0.0],
                             [0.0, 0.0, 1.0]])
"""Rotation taking Vicon room axes to Blender world axes so a performer facing Vicon +X faces Blender −Y.

``p_blender = VICON_TO_BLENDER @ p_vicon``: (x, y, z) -> (y, −x, z). A yaw
about +Z therefore keeps its value up to the constant −90° of this turn.
"""


def _rows(path: Path, what: str, columns: int) -> tuple[list[int], np.ndarray]:
    """Line numbers and values ``(F, columns)`` of a whitespace table; ``FormatError`` at the first bad row."""
    lines = numbered_lines(read_text(path, what=what))
    values = np.empty((len(lines), columns))
    for i, (number, line) in enumerate(lines):
        tokens = line.split()
        if len(tokens) != columns:
            other = {KINECT_COLUMNS: "a KERAAL Kinect file", VICON_COLUMNS: "a KERAAL Vicon file"}.get(len(tokens))
            hint = f" (this looks like {other})" if other else ""
            raise FormatError(f"expected {columns} values per line, got {len(tokens)}{hint}", path=path, line=number)
        values[i] = parse_floats(tokens, path=path, line=number, what=what)
    return [n for n, _ in lines], values


def _scalar_first(q_xyzw: np.ndarray) -> np.ndarray:
    """``(..., 4)`` x-y-z-w to w-x-y-z."""
    return np.concatenate([q_xyzw[..., 3:4], q_xyzw[..., 0:3]], axis=-1)


def columns_of(first_line: str) -> int:
    """How many whitespace-separated values the line has (175: Kinect, 119: Vicon)."""
    return len(first_line.split())


def read_keraal_kinect(path: str | os.PathLike, *, fps: float = KINECT_FPS) -> Take:
    """Read a KERAAL Kinect file into a ``Take`` (``kinect_v2``, camera space, one body ``"0"``, ``t = i / fps``)."""
    path, fps = Path(path), check_fps(fps)
    _, values = _rows(path, KINECT_WHAT, KINECT_COLUMNS)
    per_joint = values.reshape(-1, NUM_JOINTS, VALUES_PER_ITEM)
    positions = per_joint[..., 0:3]
    orientations = quaternions_or_nan(_scalar_first(per_joint[..., 3:7]))
    states = np.where(np.all(positions == 0.0, axis=-1), NOT_TRACKED, TRACKED).astype(np.int8)
    frames = [Frame(t=i / fps, seq=i, bodies=[Body(id=BODY_ID, positions=positions[i].copy(), states=states[i],
                                                   orientations=orientations[i])])
              for i in range(len(values))]
    header = TakeHeader(joint_set=KINECT_V2.name, fps=float(fps), source="keraal_kinect", space="kinect_camera",
                        meta={"imported_from": path.name})
    return Take(header, frames)


def keraal_kinect_text(take: Take, body_id: str | None = None) -> str:
    """One body of a ``kinect_v2`` take in KERAAL Kinect layout (CRLF, six decimals as the dataset has)."""
    if take.header.joint_set != KINECT_V2.name:
        raise FormatError(f"KERAAL Kinect files hold Kinect v2 bodies; this take is {take.header.joint_set!r}")
    body_id = body_id if body_id is not None else (take.body_ids or [None])[0]
    lines = []
    for frame in take.frames:
        body = next((b for b in frame.bodies if b.id == body_id), None)
        if body is None:
            continue
        p = np.where(body.states[:, None] == NOT_TRACKED, 0.0, np.nan_to_num(body.positions, nan=0.0))
        q = np.zeros((NUM_JOINTS, 4)) if body.orientations is None else np.nan_to_num(body.orientations, nan=0.0)
        rows = np.concatenate([p, q[:, 1:4], q[:, 0:1]], axis=1)
        lines.append(" ".join(f"{v:.6f}" for v in rows.ravel()) + " ")
    if not lines:
        raise FormatError(f"body {body_id} appears in no frame")
    return "\r\n".join(lines) + "\r\n"


@dataclass(frozen=True)
class ViconRecording:
    """A KERAAL Vicon take as arrays by segment, in the Vicon room frame (see the module docstring for axes).

    ``time (F,)`` seconds (``i / fps``), ``positions (F, 17, 3)`` metres,
    ``orientations (F, 17, 4)`` w-x-y-z (each target's rotation, local to
    room), ``segments`` names the 17 targets in that order.
    """

    time: np.ndarray
    positions: np.ndarray
    orientations: np.ndarray
    fps: float
    segments: tuple[str, ...] = VICON_SEGMENTS
    source: str = ""

    def index(self, segment: str) -> int:
        try:
            return self.segments.index(segment)
        except ValueError:
            raise ConfigError(f"no Vicon segment {segment!r}; known: {', '.join(self.segments)}") from None

    def position(self, segment: str) -> np.ndarray:
        """``(F, 3)`` metres, room frame."""
        return self.positions[:, self.index(segment)]

    def axis(self, segment: str, local_axis: int) -> np.ndarray:
        """``(F, 3)``: the segment's local axis ``local_axis`` (0 = x, 1 = y, 2 = z) in room coordinates."""
        w, x, y, z = np.moveaxis(self.orientations[:, self.index(segment)], -1, 0)
        # Columns of the rotation matrix of a unit quaternion (w, x, y, z).
        columns = (
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)], axis=-1),
            np.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)], axis=-1),
            np.stack([2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y)], axis=-1),
        )
        return columns[local_axis]

    def yaw_deg(self, segment: str = "Hips") -> np.ndarray:
        """``(F,)`` degrees: the segment's facing (its local +Z) about room +Z; 0 = facing room +X, CCW positive.

        Meaningful for ``Hips``, ``Chest`` and ``Head`` (local +Z points
        forward on this data). Unwrapped, so full turns stay continuous.
        """
        forward = self.axis(segment, 2)
        return np.degrees(np.unwrap(np.arctan2(forward[:, 1], forward[:, 0])))

    def line_yaw_deg(self, left: str, right: str) -> np.ndarray:
        """``(F,)`` degrees: facing from the floor projection of the right→left line (forward = left × up)."""
        quarter_turn = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # room (x, y) → (y, −x)
        return unwrap_deg(line_yaw_deg(self.position(left) @ quarter_turn.T, self.position(right) @ quarter_turn.T))

    def pelvis_yaw_deg(self) -> np.ndarray:
        """``(F,)`` degrees, from the Hips target's orientation."""
        return self.yaw_deg("Hips")

    def torso_yaw_deg(self) -> np.ndarray:
        """``(F,)`` degrees, from the Chest target's orientation."""
        return self.yaw_deg("Chest")

    def blender_positions(self) -> np.ndarray:
        """``(F, 17, 3)`` metres in Blender world axes (``VICON_TO_BLENDER``): facing room +X becomes facing −Y."""
        return self.positions @ VICON_TO_BLENDER.T


def read_keraal_vicon(path: str | os.PathLike, *, fps: float = VICON_FPS) -> ViconRecording:
    """Read a KERAAL Vicon file (millimetres) into a ``ViconRecording`` in metres."""
    path, fps = Path(path), check_fps(fps)
    numbers, values = _rows(path, VICON_WHAT, VICON_COLUMNS)
    per_segment = values.reshape(-1, len(VICON_SEGMENTS), VALUES_PER_ITEM)
    norms = np.linalg.norm(per_segment[..., 3:7], axis=-1)
    bad = np.argwhere(np.abs(norms - 1.0) > 1e-3)
    if len(bad):
        frame, seg = bad[0]
        raise FormatError(f"segment {VICON_SEGMENTS[seg]}: quaternion norm {norms[frame, seg]:.4f} is not 1",
                          path=path, line=numbers[frame])
    return ViconRecording(time=np.arange(len(values)) / fps, positions=per_segment[..., 0:3] / 1000.0,
                          orientations=_scalar_first(per_segment[..., 3:7]), fps=float(fps), source=path.name)
