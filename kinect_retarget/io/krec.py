"""The ``.krec`` take file (docs/FORMATS.md): UTF-8 NDJSON, a header line then one frame per line.

The writer appends, flushes every frame and fsyncs at least once a second, so a
crash loses at most the last second and never corrupts what came before. The
reader skips a truncated last line with a warning and rejects anything else
malformed with the file, the line and the reason.
"""

from __future__ import annotations

import json
import math
import os
import time
import warnings
from itertools import chain
from pathlib import Path
from typing import Iterable, Iterator, Sequence

import numpy as np

from ..core.skeleton import JOINT_SETS, Body, Frame, Take, TakeHeader, joint_set
from ..errors import FormatError
from . import jsonsafe

FORMAT = "krec"
VERSION = 1
SPACES = ("kinect_camera", "blender_world")
MAX_LINE_BYTES = 4 * 1024 * 1024


# ---------------------------------------------------------------- encoding


def header_to_dict(h: TakeHeader) -> dict:
    d = {"format": FORMAT, "version": VERSION, "joint_set": h.joint_set, "units": h.units,
         "space": h.space, "fps": h.fps, "source": h.source}
    if h.swaps_when_back_facing is not None:
        d["swaps_when_back_facing"] = bool(h.swaps_when_back_facing)
    elif h.space == "blender_world":
        d["swaps_when_back_facing"] = False
    if h.floor is not None:
        d["floor"] = [float(v) for v in h.floor]
    if h.sensor is not None:
        d["sensor"] = h.sensor
    if h.meta:
        d["meta"] = h.meta
    return d


def _num(v: float):
    """A float for JSON; NaN and inf become null (JSON has neither)."""
    v = float(v)
    return v if math.isfinite(v) else None


def body_to_dict(b: Body) -> dict:
    d: dict = {"id": str(b.id),
               "p": [[_num(c) for c in row] for row in np.asarray(b.positions, dtype=np.float64)],
               "s": [int(v) for v in np.asarray(b.states)]}
    if b.orientations is not None:
        q = np.asarray(b.orientations, dtype=np.float64)
        d["q"] = [None if not np.isfinite(row).all() else [float(c) for c in row] for row in q]
    if b.face_yaw is not None:
        d["face_yaw"] = float(b.face_yaw)
    if b.hands is not None:
        d["hands"] = [int(b.hands[0]), int(b.hands[1])]
    if b.clipped is not None:
        d["clipped"] = int(b.clipped)
    return d


def frame_to_dict(f: Frame) -> dict:
    d: dict = {"t": float(f.t), "seq": int(f.seq), "bodies": [body_to_dict(b) for b in f.bodies]}
    if f.meta:
        d["meta"] = f.meta
    return d


# ---------------------------------------------------------------- decoding


def header_from_dict(d: object, *, path=None, line: int | None = 1) -> TakeHeader:
    """A validated header; ``FormatError`` naming the field otherwise."""
    if not isinstance(d, dict):
        raise FormatError("the header is not a JSON object", path=path, line=line)
    if d.get("format") != FORMAT:
        raise FormatError(f"not a krec take (format is {d.get('format')!r})", path=path, line=line)
    version = d.get("version")
    if not isinstance(version, int) or version < 1:
        raise FormatError(f"bad krec version {version!r}", path=path, line=line)
    if version > VERSION:
        raise FormatError(f"krec version {version} is newer than this add-on reads ({VERSION}); update it",
                          path=path, line=line)
    js = d.get("joint_set")
    if js not in JOINT_SETS:
        raise FormatError(f"unknown joint_set {js!r}; expected one of {', '.join(JOINT_SETS)}", path=path, line=line)
    space = d.get("space", "kinect_camera")
    if space not in SPACES:
        raise FormatError(f"unknown space {space!r}; expected one of {', '.join(SPACES)}", path=path, line=line)
    fps = d.get("fps", 30.0)
    if not isinstance(fps, (int, float)) or not math.isfinite(fps) or fps <= 0:
        raise FormatError(f"fps must be a positive number, got {fps!r}", path=path, line=line)
    units = d.get("units", "m")
    if units != "m":
        raise FormatError(f"units must be 'm', got {units!r}", path=path, line=line)
    floor = d.get("floor")
    if floor is not None:
        if (not isinstance(floor, list) or len(floor) != 4
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in floor)):
            raise FormatError("floor must be four finite numbers [a, b, c, d]", path=path, line=line)
        floor = tuple(float(v) for v in floor)
    swaps = d.get("swaps_when_back_facing")
    if swaps is not None and not isinstance(swaps, bool):
        raise FormatError("swaps_when_back_facing must be true or false", path=path, line=line)
    if swaps is None and space == "blender_world":
        swaps = False
    sensor = d.get("sensor")
    meta = d.get("meta")
    return TakeHeader(joint_set=js, fps=float(fps), source=str(d.get("source", "unknown")), space=space,
                      units=units, swaps_when_back_facing=swaps, floor=floor,
                      sensor=sensor if isinstance(sensor, dict) else None,
                      meta=meta if isinstance(meta, dict) else None)


_PLAIN_COORDINATES = {float, int, type(None)}
"""The JSON value types ``_finite_or_nan`` takes as they are (a bool is not a coordinate)."""
_LIST, _THREE, _INT = frozenset({list}), frozenset({3}), frozenset({int})


def _finite_or_nan(v) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(f"{v!r} is not a number")
    return float(v)


def body_from_dict(d: object, n_joints: int) -> Body:
    """One body of a frame; ``ValueError`` with the reason when it is malformed."""
    if not isinstance(d, dict):
        raise ValueError("a body is not a JSON object")
    if "id" not in d:
        raise ValueError("a body has no id")
    p = d.get("p")
    if not isinstance(p, list) or len(p) != n_joints:
        raise ValueError(f"body {d['id']}: 'p' must list {n_joints} joints, got "
                         f"{len(p) if isinstance(p, list) else type(p).__name__}")
    # Types and lengths gathered by map (C loops: a frame's 75 coordinates cost microseconds, not a Python loop).
    if set(map(type, p)) <= _LIST and set(map(len, p)) <= _THREE and (
            kinds := set(map(type, chain.from_iterable(p)))) <= _PLAIN_COORDINATES:
        if type(None) in kinds:
            pos = np.array(p, dtype=np.float64)  # what the checks below give, in one conversion (None → NaN)
        else:  # numbers only: fromiter reads them without a nested-list walk
            pos = np.fromiter(chain.from_iterable(p), np.float64, 3 * n_joints).reshape(n_joints, 3)
    else:
        pos = np.empty((n_joints, 3))
        for i, row in enumerate(p):
            if not isinstance(row, list) or len(row) != 3:
                raise ValueError(f"body {d['id']}: joint {i} must be [x, y, z]")
            pos[i] = [_finite_or_nan(c) for c in row]
    finite = np.isfinite(pos).all(axis=1)
    all_finite = np.count_nonzero(finite) == n_joints
    if not all_finite and np.isinf(pos).any():
        raise ValueError(f"body {d['id']}: infinite coordinate")
    s = d.get("s")
    if s is None:
        states = np.full(n_joints, 2, dtype=np.int8)
    else:
        if not isinstance(s, list) or len(s) != n_joints or not (
                set(map(type, s)) <= _INT and 0 <= min(s) and max(s) <= 2 or all(
                isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 2 for v in s)):
            raise ValueError(f"body {d['id']}: 's' must list {n_joints} states in 0..2")
        states = np.array(s, dtype=np.int8)
    if not all_finite:  # a NaN position cannot be tracked, whatever the source said
        states[~finite] = 0
    q = d.get("q")
    orient = None
    if q is not None:
        if not isinstance(q, list) or len(q) != n_joints:
            raise ValueError(f"body {d['id']}: 'q' must list {n_joints} quaternions or nulls")
        orient = np.full((n_joints, 4), np.nan)
        for i, row in enumerate(q):
            if row is None:
                continue
            if not isinstance(row, list) or len(row) != 4:
                raise ValueError(f"body {d['id']}: orientation {i} must be [w, x, y, z] or null")
            v = np.array([_finite_or_nan(c) for c in row])
            if np.all(v == 0):
                continue  # Kinect v2 reports leaf joints as all zeros: no orientation.
            orient[i] = v
    face = d.get("face_yaw")
    hands = d.get("hands")
    if hands is not None:
        if not isinstance(hands, list) or len(hands) != 2 or not all(isinstance(v, int) for v in hands):
            raise ValueError(f"body {d['id']}: 'hands' must be [left, right] hand states")
        hands = (int(hands[0]), int(hands[1]))
    clipped = d.get("clipped")
    return Body(id=str(d["id"]), positions=pos, states=states, orientations=orient,
                face_yaw=None if face is None else _finite_or_nan(face), hands=hands,
                clipped=int(clipped) if isinstance(clipped, int) else None)


def frame_from_dict(d: object, n_joints: int) -> Frame:
    """One frame; ``ValueError`` with the reason when it is malformed."""
    if not isinstance(d, dict):
        raise ValueError("a frame is not a JSON object")
    t = d.get("t")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise ValueError(f"frame time 't' must be a finite number, got {t!r}")
    seq = d.get("seq", 0)
    if isinstance(seq, bool) or not isinstance(seq, int):
        raise ValueError(f"frame 'seq' must be an integer, got {seq!r}")
    bodies = d.get("bodies", [])
    if not isinstance(bodies, list):
        raise ValueError("frame 'bodies' must be a list")
    sent = d.get("sent")
    meta = d.get("meta")
    return Frame(t=float(t), seq=seq, bodies=[body_from_dict(b, n_joints) for b in bodies],
                 sent=float(sent) if isinstance(sent, (int, float)) and not isinstance(sent, bool) else None,
                 meta=meta if isinstance(meta, dict) else None)


# ---------------------------------------------------------------- files


def _json_line(raw: bytes, path, line: int):
    try:
        return jsonsafe.loads(raw)
    except jsonsafe.JSONRejected as e:
        reason = str(e).replace("not JSON (", "not valid JSON (", 1)
        raise FormatError(reason, path=path, line=line) from None


def iter_krec(path: str | os.PathLike) -> tuple[TakeHeader, Iterator[Frame]]:
    """The header and a lazy iterator over the frames of a take file."""
    path = Path(path)
    fh = open(path, "rb")
    try:
        first = fh.readline(MAX_LINE_BYTES + 1)
        if not first.strip():
            raise FormatError("empty file: no krec header", path=path, line=1)
        header = header_from_dict(_json_line(first, path, 1), path=path)
    except BaseException:
        fh.close()
        raise
    n = len(joint_set(header.joint_set))

    def frames() -> Iterator[Frame]:
        with fh:
            lineno = 1
            while True:
                raw = fh.readline(MAX_LINE_BYTES + 1)
                if not raw:
                    return
                lineno += 1
                if len(raw) > MAX_LINE_BYTES:
                    raise FormatError(f"line longer than {MAX_LINE_BYTES} bytes", path=path, line=lineno)
                if not raw.strip():
                    continue
                complete = raw.endswith(b"\n")
                try:
                    obj = jsonsafe.loads(raw)
                    frame = frame_from_dict(obj, n)
                except (ValueError, TypeError, OverflowError) as e:
                    if not complete:  # only the last line can lack its newline
                        warnings.warn(f"{path}:{lineno}: truncated last line skipped (the take was cut off)",
                                      TruncatedTakeWarning, stacklevel=2)
                        return
                    if isinstance(e, jsonsafe.JSONRejected):
                        _json_line(raw, path, lineno)  # raises the precise FormatError
                    raise FormatError(str(e), path=path, line=lineno) from None
                yield frame

    return header, frames()


class TruncatedTakeWarning(UserWarning):
    """A take's last line was incomplete (a crash mid-write) and was skipped."""


def read_krec(path: str | os.PathLike) -> Take:
    """Read a whole take file into memory."""
    header, frames = iter_krec(path)
    return Take(header, list(frames))


class KrecWriter:
    """Append-only take writer: one line per frame, flushed each frame, fsynced each ``sync_every`` s.

    Use as a context manager; ``close()`` fsyncs. Writing to an existing file
    (``append=True``) appends frames after checking its joint set and space
    match, so a recovered take can go on.
    """

    def __init__(self, path: str | os.PathLike, header: TakeHeader, *, sync_every: float = 1.0,
                 append: bool = False):
        self.path = Path(path)
        self.header = header
        self.sync_every = sync_every
        self.frames_written = 0
        exists = self.path.exists() and self.path.stat().st_size > 0
        if exists and not append:
            raise FileExistsError(f"{self.path} exists; pass append=True to continue it")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.path, "ab" if exists else "wb")
        if not exists:
            self._fh.write(_dumps(header_to_dict(header)))
            self._fh.flush()
            os.fsync(self._fh.fileno())
        else:
            self._check_existing_header()
            self._repair_tail()
        self._last_sync = time.monotonic()

    def _check_existing_header(self):
        """Appending to a take of another joint set or space would mix two takes in one file."""
        with open(self.path, "rb") as fh:
            first = fh.readline(MAX_LINE_BYTES + 1)
        if not first.endswith(b"\n"):
            return  # the header itself was cut off: _repair_tail writes it again
        try:
            existing = header_from_dict(_json_line(first, self.path, 1), path=self.path)
        except FormatError:
            self._fh.close()
            raise
        for field in ("joint_set", "space"):
            if getattr(existing, field) != getattr(self.header, field):
                self._fh.close()
                raise FormatError(f"cannot append: the take's {field} is {getattr(existing, field)!r}, "
                                  f"the new frames' is {getattr(self.header, field)!r}", path=self.path, line=1)

    def _repair_tail(self):
        """Continue after a crash: a truncated last line is cut off so new frames start clean.

        (Giving it a newline instead would leave a complete but malformed line
        in the middle of the take, which the reader rightly rejects.)
        """
        with open(self.path, "rb") as fh:
            size = fh.seek(0, os.SEEK_END)
            keep, end = 0, size
            while end > 0:
                start = max(0, end - 65536)
                fh.seek(start)
                newline = fh.read(end - start).rfind(b"\n")
                if newline >= 0:
                    keep = start + newline + 1
                    break
                end = start
        if keep < size:
            os.truncate(self.path, keep)
        if keep == 0:  # even the header was cut off: start the take again
            self._fh.write(_dumps(header_to_dict(self.header)))
            self._fh.flush()

    def write(self, frame: Frame) -> None:
        self.write_dict(frame_to_dict(frame))

    def write_dict(self, d: dict) -> None:
        """Append a frame already encoded as a dict (as the reader protocol delivers it)."""
        self._fh.write(_dumps(d))
        self._fh.flush()
        self.frames_written += 1
        now = time.monotonic()
        if now - self._last_sync >= self.sync_every:
            os.fsync(self._fh.fileno())
            self._last_sync = now

    def close(self) -> None:
        if not self._fh.closed:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()

    @property
    def closed(self) -> bool:
        return self._fh.closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _dumps(d: dict) -> bytes:
    return (json.dumps(d, separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")


def write_krec(path: str | os.PathLike, take: Take | TakeHeader, frames: Iterable[Frame] | None = None) -> Path:
    """Write a whole take atomically (temporary name, then rename): never a half-written file."""
    if isinstance(take, Take):
        header, frames = take.header, take.frames
    else:
        header = take
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    if tmp.exists():
        tmp.unlink()
    with KrecWriter(tmp, header, sync_every=math.inf) as w:
        for f in frames or ():
            w.write(f)
    os.replace(tmp, path)
    return path


# ---------------------------------------------------------------- takes being recorded

RECORDING_MARKER = ".recording"
"""Beside a take being recorded sits ``NAME.krec.recording``; one left behind marks a take a crash cut off."""


def recording_marker(take: str | os.PathLike) -> Path:
    """The marker file that says ``take`` is being recorded (docs/FORMATS.md#recording-and-recovery)."""
    return Path(str(take) + RECORDING_MARKER)


def new_take_path(folder: str | Path, stem: str = "take") -> Path:
    """A new, unused ``take_YYYYmmdd_HHMMSS[_n].krec`` in ``folder`` (created when missing)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    base = f"{stem}_{time.strftime('%Y%m%d_%H%M%S')}"
    path = folder / f"{base}.krec"
    n = 1
    while path.exists():
        path = folder / f"{base}_{n}.krec"
        n += 1
    return path


def recover_takes(folder: Path, paths: Sequence[Path] | None = None) -> list[tuple[Path, int]]:
    """Rewrite takes a crash cut off so they end cleanly; returns ``(path, frames kept)`` for each.

    Without ``paths``: every take in ``folder`` whose ``.recording`` marker was
    left behind. The complete frames are kept, a truncated last line is dropped,
    and the file is replaced atomically.
    """
    if paths is None:
        paths = [Path(str(m)[: -len(RECORDING_MARKER)]) for m in Path(folder).glob("*.krec" + RECORDING_MARKER)]
    out = []
    for path in paths:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            take = read_krec(path)
        write_krec(path, take)
        marker = recording_marker(path)
        if marker.exists():
            marker.unlink()
        out.append((path, len(take.frames)))
    return out
