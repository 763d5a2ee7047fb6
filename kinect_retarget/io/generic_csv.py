"""The generic joint CSV: a documented, hand-editable interchange for any joint set (reader and writer).

Layout (UTF-8, comma-separated, no quoting; full description in docs/FORMATS.md)::

    # kinect_retarget csv: joint_set=kinect_v2 fps=30 space=kinect_camera source=my_tool
    t,body,SpineBase_x,SpineBase_y,SpineBase_z,SpineBase_s,SpineMid_x,...
    0.000,1,0.0123,-0.3678,2.6947,2,...
    0.000,2,0.8123,-0.3601,3.1000,2,...
    0.033,1,...

* Optional ``#`` lines before the header are comments; ``key=value`` words
  in them set ``joint_set`` (one of kinect_v2, kinect_v1, azure_kinect,
  openni_15), ``fps``, ``space`` (kinect_camera or blender_world) and
  ``source``. Without ``joint_set`` it is the set whose joint names the
  header uses (Kinect v2 when names fit several); without ``fps`` it is
  estimated from the time step.
* Header row: ``t`` (seconds, required, non-decreasing), ``body`` (optional
  id, default ``"0"``), then ``<Joint>_x``, ``<Joint>_y``, ``<Joint>_z``
  (metres, all three or none per joint) and optionally ``<Joint>_s``
  (tracking state 0/1/2; default 2). Joint names are the set's own (docs/DESIGN.md#joint-sets),
  spelled exactly; any joint may be left out (it is then not tracked), any
  other column is an error so typos are caught.
* One row per body per frame; consecutive rows with the same ``t`` are one
  frame. Empty x/y/z cells mean the joint is missing (NaN, state 0); the
  text ``nan`` or ``inf`` is rejected.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.skeleton import CANONICAL, JOINT_SETS, NOT_TRACKED, TRACKED, Body, Frame, JointSet, Take, TakeHeader
from ..errors import FormatError
from ._text import atomic_write_text, numbered_lines, parse_floats, parse_int, read_text

WHAT = "generic joint CSV"
MAGIC = "# kinect_retarget csv:"
AXES = ("x", "y", "z")
SPACES = ("kinect_camera", "blender_world")
DEFAULT_BODY = "0"


@dataclass(frozen=True)
class _Columns:
    """Where each part of a row lives: ``time``, ``body`` (or None), per joint its x/y/z and state columns."""

    joint_set: JointSet
    time: int
    body: int | None
    xyz: dict[int, tuple[int, int, int]]
    state: dict[int, int]
    count: int


def looks_like_generic_csv(first_line: str) -> bool:
    """Whether a CSV's first line starts this format: the magic comment or a header row beginning with ``t``."""
    line = first_line.strip()
    return line.startswith(MAGIC) or line.split(",")[0].strip() == "t"


def _settings(comments: list[tuple[int, str]], path) -> dict[str, str]:
    settings: dict[str, str] = {}
    for number, line in comments:
        for word in line.lstrip("#").replace(":", " ").split():
            if "=" not in word:
                continue
            key, value = word.split("=", 1)
            if key in ("joint_set", "fps", "space", "source"):
                settings[key] = value
            else:
                raise FormatError(f"unknown setting {key!r} in a comment; known: joint_set, fps, space, source",
                                  path=path, line=number)
    return settings


def _choose_joint_set(names: set[str], given: str | None, path, line: int) -> JointSet:
    if given is not None:
        if given not in JOINT_SETS:
            raise FormatError(f"unknown joint_set {given!r}; expected one of {', '.join(JOINT_SETS)}",
                              path=path, line=line)
        js = JOINT_SETS[given]
        unknown = sorted(names - set(js.joints))
        if unknown:
            raise FormatError(f"joint {unknown[0]!r} is not in joint set {given} (its joints: "
                              f"{', '.join(js.joints)})", path=path, line=line)
        return js
    fitting = [js for js in JOINT_SETS.values() if names <= set(js.joints)]
    if not fitting:
        best = max(JOINT_SETS.values(), key=lambda js: len(names & set(js.joints)))
        unknown = sorted(names - set(best.joints))
        raise FormatError(f"joint {unknown[0]!r} belongs to no known joint set (closest: {best.name}, whose joints "
                          f"are {', '.join(best.joints)})", path=path, line=line)
    return CANONICAL if CANONICAL in fitting else fitting[0]


def _parse_header(line: str, settings: dict[str, str], path, number: int) -> _Columns:
    cells = [c.strip() for c in line.split(",")]
    if len(set(cells)) != len(cells):
        dup = next(c for c in cells if cells.count(c) > 1)
        raise FormatError(f"column {dup!r} appears twice in the header", path=path, line=number)
    if "t" not in cells:
        raise FormatError("the header row has no 't' (time in seconds) column", path=path, line=number)
    parts: dict[str, dict[str, int]] = {}
    for k, cell in enumerate(cells):
        if cell in ("t", "body"):
            continue
        name, _, suffix = cell.rpartition("_")
        if not name or suffix not in ("x", "y", "z", "s"):
            raise FormatError(f"column {k + 1} {cell!r} is not t, body or <Joint>_x/_y/_z/_s", path=path, line=number)
        parts.setdefault(name, {})[suffix] = k
    js = _choose_joint_set(set(parts), settings.get("joint_set"), path, number)
    xyz, state = {}, {}
    for name, found in parts.items():
        if not all(a in found for a in AXES):
            missing = [f"{name}_{a}" for a in AXES if a not in found]
            raise FormatError(f"joint {name}: column {missing[0]} is missing (give x, y and z together)",
                              path=path, line=number)
        j = js.index(name)
        xyz[j] = tuple(found[a] for a in AXES)
        if "s" in found:
            state[j] = found["s"]
    if not xyz:
        raise FormatError("the header names no joint columns (<Joint>_x, <Joint>_y, <Joint>_z)", path=path, line=number)
    return _Columns(js, cells.index("t"), cells.index("body") if "body" in cells else None, xyz, state, len(cells))


def _parse_row(cells: list[str], cols: _Columns, path, number: int) -> tuple[float, Body]:
    t = parse_floats([cells[cols.time]], path=path, line=number, what="time 't'", first_column=cols.time + 1)[0]
    body_id = DEFAULT_BODY if cols.body is None else cells[cols.body]
    if not body_id:
        raise FormatError("the body id is empty", path=path, line=number)
    n = len(cols.joint_set)
    positions = np.full((n, 3), np.nan)
    states = np.full(n, NOT_TRACKED, dtype=np.int8)
    for j, ks in cols.xyz.items():
        raw = [cells[k] for k in ks]
        if all(r == "" for r in raw):
            continue
        if any(r == "" for r in raw):
            raise FormatError(f"joint {cols.joint_set.joints[j]}: give all of x, y, z or leave all three empty",
                              path=path, line=number)
        positions[j] = parse_floats(raw, path=path, line=number, what=f"joint {cols.joint_set.joints[j]}",
                                    first_column=ks[0] + 1)
        states[j] = TRACKED
        if j in cols.state and cells[cols.state[j]] != "":
            states[j] = parse_int(cells[cols.state[j]], path=path, line=number,
                                  what=f"joint {cols.joint_set.joints[j]} state", low=0, high=2)
    return float(t), Body(id=body_id, positions=positions, states=states)


def read_generic_csv(path: str | os.PathLike) -> Take:
    """Read a generic joint CSV into a ``Take``; ``FormatError`` names the file, line and column of a problem."""
    path = Path(path)
    lines = numbered_lines(read_text(path, what=WHAT))
    comments = []
    while lines and lines[0][1].lstrip().startswith("#"):
        comments.append(lines.pop(0))
    settings = _settings(comments, path)
    if not lines:
        raise FormatError("no header row (t, body, <Joint>_x, ...) after the comments", path=path,
                          line=comments[-1][0] + 1 if comments else 1)
    header_line, header_text = lines.pop(0)
    cols = _parse_header(header_text, settings, path, header_line)
    frames: list[Frame] = []
    for number, line in lines:
        cells = [c.strip() for c in line.split(",")]
        if len(cells) != cols.count:
            raise FormatError(f"expected {cols.count} columns as in the header, got {len(cells)}", path=path,
                              line=number)
        t, body = _parse_row(cells, cols, path, number)
        if frames and t < frames[-1].t:
            raise FormatError(f"time {t:g} goes backwards (previous row {frames[-1].t:g}); sort the rows by t",
                              path=path, line=number)
        if not frames or t != frames[-1].t:
            frames.append(Frame(t=t, seq=len(frames), bodies=[]))
        if any(b.id == body.id for b in frames[-1].bodies):
            raise FormatError(f"body {body.id} appears twice at t = {t:g}", path=path, line=number)
        frames[-1].bodies.append(body)
    if not frames:
        raise FormatError("the file has a header but no data rows", path=path, line=header_line + 1)
    header = TakeHeader(joint_set=cols.joint_set.name, fps=_fps(settings, frames, path, header_line),
                        source=settings.get("source", "generic_csv"), space=_space(settings, path, header_line),
                        meta={"imported_from": path.name})
    if header.space == "blender_world":
        header.swaps_when_back_facing = False
    return Take(header, frames)


def _fps(settings: dict[str, str], frames: list[Frame], path, line: int) -> float:
    if "fps" in settings:
        try:
            fps = float(settings["fps"])
        except ValueError:
            fps = math.nan
        if not math.isfinite(fps) or fps <= 0:
            raise FormatError(f"fps={settings['fps']} must be a positive number", path=path, line=line)
        return fps
    if len(frames) < 2:
        return 30.0
    return round(1.0 / float(np.median(np.diff([f.t for f in frames]))), 3)


def _space(settings: dict[str, str], path, line: int) -> str:
    space = settings.get("space", "kinect_camera")
    if space not in SPACES:
        raise FormatError(f"space={space} must be one of {', '.join(SPACES)}", path=path, line=line)
    return space


def _word(text: str) -> str:
    """``text`` as one word of the settings comment (no spaces, colons or equals signs)."""
    return "".join("_" if c.isspace() or c in ":=" else c for c in text) or "unknown"


def _cell(v: float) -> str:
    return repr(float(v)) if math.isfinite(v) else ""


def generic_csv_text(take: Take) -> str:
    """The take as a generic joint CSV: every joint of its set with x, y, z and state; NaN as empty cells."""
    h = take.header
    js = JOINT_SETS[h.joint_set]
    for frame in take.frames:
        for body in frame.bodies:
            if "," in body.id or not body.id.strip():
                raise FormatError(f"body id {body.id!r} cannot be written to CSV (empty or has a comma)")
    lines = [f"{MAGIC} joint_set={h.joint_set} fps={h.fps!r} space={h.space} source={_word(h.source)}",
             ",".join(["t", "body"] + [f"{name}_{suffix}" for name in js.joints for suffix in ("x", "y", "z", "s")])]
    for frame in take.frames:
        for body in frame.bodies:
            cells = [repr(float(frame.t)), body.id]
            for p, s in zip(body.positions, body.states):
                finite = bool(np.isfinite(p).all())
                cells.extend([_cell(p[0]), _cell(p[1]), _cell(p[2])] if finite else ["", "", ""])
                cells.append(str(int(s)) if finite else "")
            lines.append(",".join(cells))
    return "\n".join(lines) + "\n"


def write_generic_csv(path: str | os.PathLike, take: Take) -> Path:
    """Write a take as a generic joint CSV, atomically (orientations, hands and face yaw are not kept)."""
    return atomic_write_text(path, generic_csv_text(take))
