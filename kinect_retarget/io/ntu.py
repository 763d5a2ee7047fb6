"""NTU RGB+D ``.skeleton`` files (Kinect v2, 25 joints, 30 fps): reader and writer.

Layout (whitespace-separated text, one record per line, CRLF or LF)::

    <frame count>
    per frame:  <body count>
      per body: bodyID clipedEdges handLeftConfidence handLeftState
                handRightConfidence handRightState isRestricted leanX leanY trackingState
                <joint count = 25>
                25 lines: x y z depthX depthY colorX colorY
                          orientationW orientationX orientationY orientationZ trackingState

Positions are Kinect v2 camera space in metres; orientations are already
w-x-y-z (all zeros for leaf joints, read as "no orientation", NaN). Body ids
are kept as strings: they exceed 2**53 and would lose digits as floats. The
2D depth/colour pixel coordinates, hand confidences, lean and restriction
flags are not kept (nothing downstream uses them); the writer fills the pixel
columns from an approximate pinhole model of the Kinect v2 cameras and the
rest with zeros, so files it writes have the exact NTU layout.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.skeleton import HAND_LASSO, KINECT_V2, NUM_JOINTS, Body, Frame, Take, TakeHeader
from ..errors import FormatError
from ._text import (
    LineCursor, atomic_write_text, check_fps, parse_floats, parse_int, parse_states, quaternions_or_nan, read_text,
)

WHAT = "NTU RGB+D skeleton"
FPS = 30.0
MAX_BODIES = 6  # Kinect v2 tracks at most six people
BODY_FIELDS = 10
JOINT_FIELDS = 12

# Approximate Kinect v2 intrinsics (pixels), only used to fill the 2D columns
# when writing; the reader ignores those columns.
_DEPTH_F, _DEPTH_C = 365.5, (256.0, 212.0)
_COLOR_F, _COLOR_C = 1081.4, (959.5, 539.5)


def read_ntu(path: str | os.PathLike, *, fps: float = FPS) -> Take:
    """Read an NTU RGB+D ``.skeleton`` file into a ``Take`` (joint set ``kinect_v2``, camera space).

    Frame ``i`` is at ``t = i / fps`` seconds. Frames with no body are kept
    (empty ``bodies``), so time stays regular. ``FormatError`` names the file
    and line of anything that does not follow the layout.
    """
    path, fps = Path(path), check_fps(fps)
    cursor = LineCursor(path, read_text(path, what=WHAT), what=WHAT)
    first = cursor.take("the frame count").split()
    if len(first) != 1:
        raise cursor.error(f"the first line must be the frame count alone, got {len(first)} values; "
                           f"is this an NTU RGB+D .skeleton file?")
    n_frames = parse_int(first[0], path=path, line=cursor.line, what="frame count", low=1)
    frames = []
    for index in range(n_frames):
        frames.append(_read_frame(cursor, index, fps))
    if not cursor.exhausted:
        number, _ = next(cursor.remaining())
        raise FormatError(f"unexpected data after the last of {n_frames} frames (wrong frame count?)",
                          path=path, line=number)
    header = TakeHeader(joint_set=KINECT_V2.name, fps=float(fps), source="ntu_rgbd",
                        space="kinect_camera", meta={"imported_from": path.name})
    return Take(header, frames)


def _read_frame(cursor: LineCursor, index: int, fps: float) -> Frame:
    tokens = cursor.take(f"the body count of frame {index}").split()
    if len(tokens) != 1:
        raise cursor.error(f"frame {index}: expected the body count alone on its line, got {len(tokens)} values")
    n_bodies = parse_int(tokens[0], path=cursor.path, line=cursor.line, what=f"frame {index} body count",
                         low=0, high=MAX_BODIES)
    bodies = [_read_body(cursor, index) for _ in range(n_bodies)]
    ids = [b.id for b in bodies]
    if len(set(ids)) != len(ids):
        raise cursor.error(f"frame {index}: the same body id appears twice ({ids})")
    return Frame(t=index / fps, seq=index, bodies=bodies)


def _read_body(cursor: LineCursor, index: int) -> Body:
    path = cursor.path
    tokens = cursor.take(f"a body line of frame {index}").split()
    if len(tokens) != BODY_FIELDS:
        raise cursor.error(f"frame {index}: a body line has {BODY_FIELDS} values (bodyID clipedEdges ... "
                           f"trackingState), got {len(tokens)}")
    body_id = tokens[0]
    if not body_id.isdigit():
        raise cursor.error(f"frame {index}: body id {body_id[:40]!r} is not a non-negative integer")
    line = cursor.line
    clipped = parse_int(tokens[1], path=path, line=line, what="clipedEdges", low=0)
    hand_left = parse_int(tokens[3], path=path, line=line, what="handLeftState", low=0, high=HAND_LASSO)
    hand_right = parse_int(tokens[5], path=path, line=line, what="handRightState", low=0, high=HAND_LASSO)
    for k, what in ((2, "handLeftConfidence"), (4, "handRightConfidence"), (6, "isRestricted"),
                    (9, "trackingState")):
        parse_int(tokens[k], path=path, line=line, what=what, low=0)  # checked, not kept
    parse_floats(tokens[7:9], path=path, line=line, what="leanX/leanY", first_column=8)
    n_joints_tokens = cursor.take(f"the joint count of body {body_id}").split()
    if len(n_joints_tokens) != 1:
        raise cursor.error(f"body {body_id}: expected the joint count alone on its line")
    parse_int(n_joints_tokens[0], path=path, line=cursor.line, what=f"body {body_id} joint count",
              low=NUM_JOINTS, high=NUM_JOINTS)
    values = np.empty((NUM_JOINTS, JOINT_FIELDS))
    for j, name in enumerate(KINECT_V2.joints):
        row = cursor.take(f"joint {name} of body {body_id}").split()
        if len(row) != JOINT_FIELDS:
            raise cursor.error(f"body {body_id} joint {name}: expected {JOINT_FIELDS} values "
                               f"(x y z depthX depthY colorX colorY qW qX qY qZ state), got {len(row)}")
        values[j] = parse_floats(row, path=path, line=cursor.line, what=f"body {body_id} joint {name}")
        parse_states(values[j, 11:], path=path, line=cursor.line, what=f"body {body_id} joint {name}")
    return Body(id=body_id, positions=values[:, 0:3].copy(), states=values[:, 11].astype(np.int8),
                orientations=quaternions_or_nan(values[:, 7:11]), hands=(hand_left, hand_right),
                clipped=clipped)


def _project(p: np.ndarray, focal: float, centre: tuple[float, float]) -> np.ndarray:
    """Pinhole pixels ``(J, 2)`` of camera-space points ``(J, 3)``; image x grows toward the sensor's right."""
    z = np.where(np.abs(p[:, 2]) > 1e-6, p[:, 2], np.nan)
    uv = np.stack([centre[0] + focal * p[:, 0] / z, centre[1] - focal * p[:, 1] / z], axis=1)
    return np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)


def _fmt(v: float) -> str:
    """Shortest text that reads back as exactly the same float64."""
    return repr(float(v))


def ntu_text(take: Take) -> str:
    """The take in NTU layout (CRLF line ends, as the dataset ships). Only ``kinect_v2`` takes fit."""
    if take.header.joint_set != KINECT_V2.name:
        raise FormatError(f"NTU files hold Kinect v2 bodies; this take is {take.header.joint_set!r}")
    if not take.frames:
        raise FormatError("the take has no frames; an NTU file needs at least one")
    lines = [str(len(take.frames))]
    for frame in take.frames:
        if len(frame.bodies) > MAX_BODIES:
            raise FormatError(f"frame {frame.seq} has {len(frame.bodies)} bodies; NTU allows {MAX_BODIES}")
        lines.append(str(len(frame.bodies)))
        for body in frame.bodies:
            lines.extend(_body_lines(body))
    return "\r\n".join(lines) + "\r\n"


def _body_lines(body: Body) -> list[str]:
    if not str(body.id).isdigit():
        raise FormatError(f"NTU body ids are non-negative integers; got {body.id!r}")
    hands = body.hands if body.hands is not None else (0, 0)
    clipped = body.clipped if body.clipped is not None else 0
    lines = [f"{body.id} {int(clipped)} 0 {int(hands[0])} 0 {int(hands[1])} 0 0 0 2", str(NUM_JOINTS)]
    positions = np.nan_to_num(np.asarray(body.positions, dtype=np.float64), nan=0.0)
    depth = _project(positions, _DEPTH_F, _DEPTH_C)
    color = _project(positions, _COLOR_F, _COLOR_C)
    if body.orientations is None:
        q = np.zeros((NUM_JOINTS, 4))
    else:
        q = np.nan_to_num(np.asarray(body.orientations, dtype=np.float64), nan=0.0)
    for j in range(NUM_JOINTS):
        pixels = " ".join(f"{v:.7g}" for v in (*depth[j], *color[j]))  # as NTU prints them; never read back
        xyz = " ".join(_fmt(v) for v in positions[j])
        quat = " ".join(_fmt(v) for v in q[j])
        lines.append(f"{xyz} {pixels} {quat} {int(body.states[j])}")
    return lines


def write_ntu(path: str | os.PathLike, take: Take) -> Path:
    """Write a ``kinect_v2`` take as an NTU RGB+D ``.skeleton`` file, atomically.

    Frame times are not stored (NTU is a fixed 30 fps); positions and
    orientations read back bit for bit; NaN positions are written as 0 with
    their state (a NaN position is never tracked).
    """
    return atomic_write_text(path, ntu_text(take))
