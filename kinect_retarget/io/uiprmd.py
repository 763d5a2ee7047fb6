"""UI-PRMD Kinect v2 files: a positions file and an angles file that together make one take.

The University of Idaho Physical Rehabilitation Movements Dataset stores each
repetition as two comma-separated tables, one frame a line, 22 joints × 3
values (``mMM_sSS_eEE_positions[_inc].txt[.gz]`` and the matching
``..._angles[_inc].txt[.gz]``, 30 fps). The layout, as measured on the data
(docs/FORMATS.md gives the evidence):

* ``UIPRMD_JOINTS`` order; every joint but the Waist has its parent
  (``UIPRMD_PARENTS``).
* **Positions are hierarchical**: the Waist is absolute, every other joint is
  an offset in its parent's frame, in centimetres.
* **Angles** are each joint's local rotation in degrees, columns about X, Y,
  Z, composed as ``Rz · Rx · Ry``; a joint sits at its parent's position plus
  the offset turned by the parent's accumulated rotation (BVH-style forward
  kinematics). Of the six orders only this one keeps the feet in place while
  the body stands up from a chair.
* The resulting frame is the Kinect camera frame turned 180° about the
  vertical: ``(−x, y, −z) / 100`` is Kinect camera space in metres.
* The vertical is true: a standing subject's trunk is within a few degrees
  of +y in every movement, so the reader writes a level floor plane (under
  the feet's 5th-percentile height) into the take's header. Fitting the tilt
  from the feet instead fails on these takes: a leg raised toward the sensor
  spans a metre of depth and tilted the body by 25–50°.
* A joint is the *start* of its segment: "L-upper arm" is the shoulder,
  "L-forearm" the elbow, "L-hand" the wrist; "Head" is the Kinect's Neck and
  "HeadTip" its Head.

The Kinect v2 body has three joints per hand the files lack: ``HandLeft``,
``HandTipLeft`` and ``ThumbLeft`` (and the right twins) are placed on the
forearm's line past the wrist and marked inferred. Given either file of a
pair, the reader finds the other by name in the same folder or in the sibling
folder (``kinect_pos`` ↔ ``kinect_ang``, ``kinect_pos_inc`` ↔ ``kinect_ang_inc``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..core.skeleton import INFERRED, KINECT_V2, NUM_JOINTS, TRACKED, Body, Frame, Take, TakeHeader
from ..errors import FormatError
from ._text import check_fps, numbered_lines, parse_floats, read_text

WHAT = "UI-PRMD Kinect table"
FPS = 30.0
UIPRMD_JOINTS = (
    "Waist", "Spine", "Chest", "Neck", "Head", "HeadTip",
    "L-collar", "L-upper arm", "L-forearm", "L-hand",
    "R-collar", "R-upper arm", "R-forearm", "R-hand",
    "L-upper leg", "L-lower leg", "L-foot", "L-toes",
    "R-upper leg", "R-lower leg", "R-foot", "R-toes",
)
UIPRMD_PARENTS = (-1, 0, 1, 2, 3, 4, 2, 6, 7, 8, 2, 10, 11, 12, 0, 14, 15, 16, 0, 18, 19, 20)
COLUMNS = len(UIPRMD_JOINTS) * 3
EULER_ORDER = "zxy"
"""A joint's local rotation is ``R(z) · R(x) · R(y)`` of its angles' Z, X and Y columns."""
TO_KINECT_CAMERA = np.array([-0.01, 0.01, -0.01])
"""Per-axis factor from the files' frame (cm, turned 180° about the vertical) to Kinect camera space (m)."""
KINECT_FROM_UIPRMD = {
    "SpineBase": "Waist", "SpineMid": "Spine", "SpineShoulder": "Chest", "Neck": "Head", "Head": "HeadTip",
    "ShoulderLeft": "L-upper arm", "ElbowLeft": "L-forearm", "WristLeft": "L-hand",
    "ShoulderRight": "R-upper arm", "ElbowRight": "R-forearm", "WristRight": "R-hand",
    "HipLeft": "L-upper leg", "KneeLeft": "L-lower leg", "AnkleLeft": "L-foot", "FootLeft": "L-toes",
    "HipRight": "R-upper leg", "KneeRight": "R-lower leg", "AnkleRight": "R-foot", "FootRight": "R-toes",
}
HAND_EXTENSION = {"Hand": 0.35, "HandTip": 0.6, "Thumb": 0.45}
"""Where the missing hand joints are put: past the wrist by this share of the forearm's length, on its line."""
FEET = ("AnkleLeft", "AnkleRight", "FootLeft", "FootRight")
_NAME = re.compile(r"^(?P<stem>.+)_(?P<kind>positions|angles)(?P<inc>_inc)?\.txt(?:\.gz)?$", re.IGNORECASE)


def is_uiprmd_name(path: str | os.PathLike) -> bool:
    """Whether a file name follows UI-PRMD's ``…_positions[_inc].txt[.gz]`` / ``…_angles…`` pattern."""
    return _NAME.match(Path(path).name) is not None


def looks_like_uiprmd(first_line: str) -> bool:
    """A first line of 66 comma-separated values."""
    return first_line.count(",") == COLUMNS - 1


def pair_of(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(positions file, angles file)`` of the take ``path`` belongs to; ``FormatError`` if the twin is missing."""
    path = Path(path)
    m = _NAME.match(path.name)
    if m is None:
        raise FormatError("a UI-PRMD file is named <take>_positions[_inc].txt[.gz] or <take>_angles[_inc].txt[.gz]",
                          path=path)
    kind = m["kind"].lower()
    other_kind = "angles" if kind == "positions" else "positions"
    other_name = path.name[:m.start("kind")] + other_kind + path.name[m.end("kind"):]
    swap = {"pos": "ang", "ang": "pos"}
    mine = kind[:3]
    folders = [path.parent]
    if mine in path.parent.name:
        folders.append(path.parent.parent / path.parent.name.replace(mine, swap[mine]))
    for folder in folders:
        other = folder / other_name
        if other.is_file():
            return (path, other) if kind == "positions" else (other, path)
    raise FormatError(f"a UI-PRMD take needs both files; its {other_kind} file {other_name} is in neither "
                      f"{' nor '.join(str(f) for f in folders)}", path=path)


def _table(path: Path) -> np.ndarray:
    """``(F, 22, 3)`` of one file; ``FormatError`` at the first bad line."""
    lines = numbered_lines(read_text(path, what=WHAT))
    values = np.empty((len(lines), COLUMNS))
    for i, (number, line) in enumerate(lines):
        tokens = line.split(",")
        if len(tokens) != COLUMNS:
            raise FormatError(f"expected {COLUMNS} comma-separated values (22 joints x 3), got {len(tokens)}",
                              path=path, line=number)
        values[i] = parse_floats(tokens, path=path, line=number, what=WHAT)
    return values.reshape(-1, len(UIPRMD_JOINTS), 3)


def _rotation(axis: int, deg: np.ndarray) -> np.ndarray:
    """``(F, 3, 3)`` rotations about one axis (0 = x, 1 = y, 2 = z) by ``deg (F,)``."""
    r = np.radians(deg)
    c, s = np.cos(r), np.sin(r)
    out = np.zeros(deg.shape + (3, 3))
    i, j = [k for k in range(3) if k != axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    sign = 1.0 if axis != 1 else -1.0  # about y the sine's sign flips (right-handed: z × x = y)
    out[..., i, j] = -sign * s
    out[..., j, i] = sign * s
    return out


def forward_kinematics(offsets: np.ndarray, angles: np.ndarray, order: str = EULER_ORDER) -> np.ndarray:
    """Joint positions ``(F, 22, 3)`` (the files' frame and units) from ``offsets`` and Euler ``angles (F, 22, 3)``.

    ``order`` names the axes left to right in the product making a joint's
    local rotation (``"zxy"``: ``Rz · Rx · Ry``); others are for tests.
    """
    frames = len(offsets)
    out = np.zeros_like(offsets)
    world = [None] * len(UIPRMD_JOINTS)
    for j, parent in enumerate(UIPRMD_PARENTS):
        local = np.broadcast_to(np.eye(3), (frames, 3, 3))
        for axis in order:
            k = "xyz".index(axis)
            local = local @ _rotation(k, angles[:, j, k])
        if parent < 0:
            out[:, j] = offsets[:, j]
            world[j] = local
        else:
            out[:, j] = out[:, parent] + np.einsum("fij,fj->fi", world[parent], offsets[:, j])
            world[j] = world[parent] @ local
    return out


def kinect_positions(joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(positions (F, 25, 3) Kinect camera metres, states (F, 25))`` from UI-PRMD joints ``(F, 22, 3)``."""
    cam = joints * TO_KINECT_CAMERA
    index = {n: i for i, n in enumerate(UIPRMD_JOINTS)}
    out = np.full((len(cam), NUM_JOINTS, 3), np.nan)
    states = np.full((len(cam), NUM_JOINTS), TRACKED, dtype=np.int8)
    for kinect, name in KINECT_FROM_UIPRMD.items():
        out[:, KINECT_V2.index(kinect)] = cam[:, index[name]]
    for side in ("Left", "Right"):
        elbow = out[:, KINECT_V2.index(f"Elbow{side}")]
        wrist = out[:, KINECT_V2.index(f"Wrist{side}")]
        for joint, share in HAND_EXTENSION.items():
            k = KINECT_V2.index(f"{joint}{side}")
            out[:, k] = wrist + share * (wrist - elbow)
            states[:, k] = INFERRED
    return out, states


def read_uiprmd(path: str | os.PathLike, *, fps: float = FPS) -> Take:
    """Read the UI-PRMD take ``path`` belongs to (either file of the pair) as a ``kinect_v2`` camera-space ``Take``."""
    fps = check_fps(fps)
    pos_path, ang_path = pair_of(path)
    offsets, angles = _table(pos_path), _table(ang_path)
    if len(offsets) != len(angles):
        raise FormatError(f"mismatched pair: {len(offsets)} frames of positions but {len(angles)} of angles in "
                          f"{ang_path.name}", path=pos_path, line=min(len(offsets), len(angles)) + 1)
    positions, states = kinect_positions(forward_kinematics(offsets, angles))
    frames = [Frame(t=i / fps, seq=i, bodies=[Body(id="0", positions=positions[i], states=states[i])])
              for i in range(len(positions))]
    feet = positions[:, [KINECT_V2.index(n) for n in FEET], 1]
    floor = (0.0, 1.0, 0.0, -float(np.percentile(feet, 5)))  # level, under the feet (camera space, metres)
    header = TakeHeader(joint_set=KINECT_V2.name, fps=float(fps), source="ui_prmd", space="kinect_camera",
                        floor=floor, meta={"imported_from": pos_path.name, "angles_from": ang_path.name})
    return Take(header, frames)
