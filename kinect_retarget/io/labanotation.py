"""Kinect v2 joint CSVs in the layout of Microsoft's Labanotation Suite: reader and writer.

One frame per line, no header row, comma-separated, usually with a trailing
comma::

    <timestamp>, then for each of the 25 Kinect v2 joints in SDK order: x, y, z, trackingState

The timestamp is the Kinect's ``RelativeTime`` in 100 ns ticks; frame times
are seconds since the first frame. Positions are Kinect v2 camera space in
metres, states 0/1/2. One body per file (its id is ``"0"``). The recording
rate is estimated from the median tick step (nominally 30 fps).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..core.skeleton import KINECT_V2, NUM_JOINTS, Body, Frame, Take, TakeHeader
from ..errors import FormatError
from ._text import atomic_write_text, numbered_lines, parse_floats, parse_int, parse_states, read_text

WHAT = "Labanotation Kinect v2 CSV"
TICKS_PER_SECOND = 10_000_000
COLUMNS = 1 + 4 * NUM_JOINTS
BODY_ID = "0"


def _fields(line: str) -> list[str]:
    fields = [f.strip() for f in line.split(",")]
    if len(fields) == COLUMNS + 1 and fields[-1] == "":
        fields.pop()  # the trailing comma the Suite writes
    return fields


def looks_like_labanotation(first_line: str) -> bool:
    """Whether a CSV's first line has this layout: 101 numeric fields, the first an integer tick."""
    fields = _fields(first_line.rstrip("\r\n"))
    if len(fields) != COLUMNS or not fields[0].lstrip("-").isdigit():
        return False
    try:
        [float(f) for f in fields[1:]]
    except ValueError:
        return False
    return True


def read_labanotation_csv(path: str | os.PathLike) -> Take:
    """Read a Labanotation-layout CSV into a ``Take`` (``kinect_v2``, camera space, one body ``"0"``).

    Timestamps must increase strictly; ``FormatError`` names the file and line
    of any row with the wrong number of columns, a non-number, NaN or inf.
    """
    path = Path(path)
    rows = numbered_lines(read_text(path, what=WHAT))
    ticks = np.empty(len(rows), dtype=np.int64)
    positions = np.empty((len(rows), NUM_JOINTS, 3))
    states = np.empty((len(rows), NUM_JOINTS), dtype=np.int8)
    for i, (number, line) in enumerate(rows):
        fields = _fields(line)
        if len(fields) != COLUMNS:
            hint = " (is this a generic CSV with a header row?)" if i == 0 else ""
            raise FormatError(f"expected {COLUMNS} columns (timestamp + 25 joints x 4), got {len(fields)}{hint}",
                              path=path, line=number)
        ticks[i] = parse_int(fields[0], path=path, line=number, what="timestamp (100 ns ticks)")
        values = parse_floats(fields[1:], path=path, line=number, what="joint values", first_column=2)
        values = values.reshape(NUM_JOINTS, 4)
        positions[i] = values[:, :3]
        states[i] = parse_states(values[:, 3], path=path, line=number, what="joint values")
        if i and ticks[i] <= ticks[i - 1]:
            raise FormatError(f"timestamp {ticks[i]} does not increase (previous row {ticks[i - 1]})",
                              path=path, line=number)
    t = (ticks - ticks[0]) / TICKS_PER_SECOND
    frames = [Frame(t=float(t[i]), seq=i, bodies=[Body(id=BODY_ID, positions=positions[i], states=states[i])])
              for i in range(len(rows))]
    fps = 30.0
    if len(rows) > 1:
        fps = round(TICKS_PER_SECOND / float(np.median(np.diff(ticks))), 2)
    header = TakeHeader(joint_set=KINECT_V2.name, fps=fps, source="labanotation_csv", space="kinect_camera",
                        meta={"imported_from": path.name, "first_tick": int(ticks[0])})
    return Take(header, frames)


def labanotation_text(take: Take, body_id: str | None = None, *, first_tick: int | None = None) -> str:
    """One body of a ``kinect_v2`` take in the Labanotation layout (frames without that body are left out).

    Ticks are ``first_tick + round(t * 1e7)``; ``first_tick`` defaults to the
    take's ``meta["first_tick"]`` (kept when the take was read from such a
    CSV) or 0. NaN positions cannot be written in this format.
    """
    if take.header.joint_set != KINECT_V2.name:
        raise FormatError(f"the Labanotation layout holds Kinect v2 bodies; this take is {take.header.joint_set!r}")
    if body_id is None:
        ids = take.body_ids
        if not ids:
            raise FormatError("the take has no bodies to write")
        body_id = ids[0]
    if first_tick is None:
        first_tick = int((take.header.meta or {}).get("first_tick", 0))
    lines = []
    for frame in take.frames:
        body = next((b for b in frame.bodies if b.id == body_id), None)
        if body is None:
            continue
        if not np.isfinite(body.positions).all():
            raise FormatError(f"frame {frame.seq}: body {body_id} has NaN positions, which this CSV cannot hold")
        cells = [str(first_tick + int(round(frame.t * TICKS_PER_SECOND)))]
        for p, s in zip(body.positions, body.states):
            cells.extend([repr(float(p[0])), repr(float(p[1])), repr(float(p[2])), str(int(s))])
        lines.append(",".join(cells) + ",")
    if not lines:
        raise FormatError(f"body {body_id} appears in no frame")
    return "\n".join(lines) + "\n"


def write_labanotation_csv(path: str | os.PathLike, take: Take, body_id: str | None = None) -> Path:
    """Write one body of a take as a Labanotation-layout CSV, atomically."""
    return atomic_write_text(path, labanotation_text(take, body_id))
