"""MSR Action3D skeleton text (Kinect v1, 20 joints, one action per file): reader.

Layout (whitespace-separated, no header, no timestamps): 20 lines per frame,
each ``x y z confidence``. Positions are metres in the sensor's camera space
(y up, z the depth away from the sensor, x to the sensor's left: a
right-handed frame, the Kinect SDK convention), captured at about 15 fps.

The 20 joints are in MSR's own order, not the Kinect SDK v1 order. We worked
it out from the data (``tests/core/test_io_msr_action3d.py`` checks it on every
real file): the head is the highest joint and the feet the lowest; bone
lengths stay constant over a take; the left joint of every pair has the
smaller x when the performer faces the sensor; and the side that moves in the
one-arm and one-leg actions (high arm wave, forward kick), which the
performers were asked to do with the right arm or leg, is the second of each
pair (``MSR_ORDER``).

``confidence`` is not a Kinect tracking state: the spine, hip-centre and foot
joints carry 0 in almost every frame although their positions are plausible.
So a joint with confidence >= 0.5 is tracked and any other is inferred, and
only a joint at exactly (0, 0, 0) is lost (not tracked, NaN). A frame whose 20
joints are all (0, 0, 0) has no body (the frame is kept, so time stays regular).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..core.skeleton import INFERRED, KINECT_V1, NOT_TRACKED, TRACKED, Body, Frame, Take, TakeHeader
from ..errors import FormatError
from ._text import check_fps, numbered_lines, parse_floats, read_text

WHAT = "MSR Action3D skeleton"
FPS = 15.0
JOINTS = 20
COLUMNS = 4  # x y z confidence
BODY_ID = "0"
TRACKED_CONFIDENCE = 0.5

MSR_ORDER = (
    "ShoulderLeft", "ShoulderRight", "ShoulderCenter", "Spine",
    "HipLeft", "HipRight", "HipCenter",
    "ElbowLeft", "ElbowRight", "WristLeft", "WristRight", "HandLeft", "HandRight",
    "KneeLeft", "KneeRight", "AnkleLeft", "AnkleRight", "FootLeft", "FootRight",
    "Head",
)
"""Kinect v1 joint name of each of the 20 lines of an MSR Action3D frame, in file order."""

_TO_V1 = np.array([MSR_ORDER.index(n) for n in KINECT_V1.joints])  # v1 joint k = MSR line _TO_V1[k]


def looks_like_msr(first_line: str) -> bool:
    """Whether a ``.txt`` file's first line has the MSR layout (four numbers)."""
    return len(first_line.split()) == COLUMNS


def read_msr_action3d(path: str | os.PathLike, *, fps: float = FPS) -> Take:
    """Read an MSR Action3D ``*_skeleton3D.txt`` into a ``Take`` (``kinect_v1``, camera space, body ``"0"``).

    Frame ``i`` is at ``t = i / fps``. ``FormatError`` names the file and line
    of a line that is not four finite numbers, and the file when its line
    count is not a whole number of 20-joint frames.
    """
    path, fps = Path(path), check_fps(fps)
    lines = numbered_lines(read_text(path, what=WHAT))
    values = np.empty((len(lines), COLUMNS))
    for i, (number, line) in enumerate(lines):
        tokens = line.split()
        if len(tokens) != COLUMNS:
            raise FormatError(f"expected {COLUMNS} values per line (x y z confidence), got {len(tokens)}",
                              path=path, line=number)
        values[i] = parse_floats(tokens, path=path, line=number, what=WHAT)
    if len(values) % JOINTS:
        raise FormatError(f"{len(values)} lines is not a whole number of {JOINTS}-joint frames "
                          f"({len(values) // JOINTS} frames and {len(values) % JOINTS} lines over; truncated?)",
                          path=path, line=lines[-1][0])
    per_frame = values.reshape(-1, JOINTS, COLUMNS)[:, _TO_V1]  # (F, 20, 4) in Kinect v1 order
    positions = per_frame[..., :3].copy()
    lost = np.all(positions == 0.0, axis=-1)
    positions[lost] = np.nan
    states = np.where(per_frame[..., 3] >= TRACKED_CONFIDENCE, TRACKED, INFERRED)
    states = np.where(lost, NOT_TRACKED, states).astype(np.int8)
    frames = []
    for i in range(len(per_frame)):
        bodies = [] if lost[i].all() else [Body(id=BODY_ID, positions=positions[i], states=states[i])]
        frames.append(Frame(t=i / fps, seq=i, bodies=bodies))
    header = TakeHeader(joint_set=KINECT_V1.name, fps=float(fps), source="msr_action3d", space="kinect_camera",
                        meta={"imported_from": path.name})
    return Take(header, frames)


ACTIONS = {
    "a01": "high_arm_wave", "a12": "side_boxing", "a13": "bend", "a14": "forward_kick", "a15": "side_kick",
    "a16": "jogging", "a17": "tennis_swing", "a18": "tennis_serve", "a19": "golf_swing", "a20": "pick_up_throw",
}
"""Label of each MSR action number (the whole-body actions of the set; README of the data folder)."""

_NAME = re.compile(r"^a(\d\d)_s(\d\d)_e(\d\d)_skeleton3D\.txt$")


def manifest_entries(folder: str | os.PathLike, relative_to: str | os.PathLike) -> list[dict]:
    """Classifier manifest entries (docs/FORMATS.md) for every MSR file in ``folder`` that has a body.

    ``file`` is relative to ``relative_to`` (the manifest's folder); ``subject``
    is ``s01``…``s10``. Files with no frame holding a body are left out (the set
    has one: every frame all zeros).
    """
    folder, base = Path(folder), Path(relative_to)
    out = []
    for path in sorted(folder.iterdir()):
        m = _NAME.match(path.name)
        if not m or f"a{m.group(1)}" not in ACTIONS:
            continue
        if not read_msr_action3d(path).body_ids:
            continue
        out.append({"file": os.path.relpath(path, base), "label": ACTIONS[f"a{m.group(1)}"],
                    "subject": f"s{m.group(2)}"})
    return out
