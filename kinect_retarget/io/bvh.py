"""BVH motion capture: parse, write, forward kinematics, and the mocap as a ground-truth Kinect v2 take.

A BVH file is a joint hierarchy (``ROOT`` / ``JOINT`` / ``End Site`` blocks with
``OFFSET`` and ``CHANNELS``) followed by ``MOTION``: ``Frames:``, ``Frame Time:``
and one row of channel values per frame. Channels may come in any order and
count per joint; rotations are in degrees and compose in the order listed
(``Zrotation Yrotation Xrotation`` means ``R = Rz · Ry · Rx`` applied to the
child offset). Position channels, where a joint has them, replace its offset
(as Blender's own importer reads them).

Units: the file's numbers times ``scale`` metres. ``scale="auto"`` picks, from
the rest skeleton's size, one of metres, centimetres, millimetres, inches and
the CMU convention (ASF ``length 0.45`` inches: 2.54 / 45 = 0.056444 m per
unit; verified on ``131_03.bvh`` against ``scaled_131_03.bvh``, the same clip
in metres: every offset and root position agrees to 1e-5 of that ratio).

Axes: BVH is Y-up with the character facing +Z; Blender world is Z-up with
characters facing −Y, so ``(x, y, z)_bvh → (x, −z, y)`` (a proper rotation,
+90° about X).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..core.simulator import KINECT_FPS, simulate_take
from ..core.skeleton import KINECT_V2, NUM_JOINTS, TRACKED, Body, Frame, Take, TakeHeader
from ..errors import ConfigError, FormatError
from ._text import atomic_write_text, read_text

CMU_UNIT_M = 2.54 / 45.0
"""Metres per unit of raw CMU BVH (ASF ``length 0.45``: one unit is 1/0.45 inch)."""

UNITS_M = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": CMU_UNIT_M}
"""Named scales accepted by ``scale=`` (metres per file unit)."""

TYPICAL_BODY_SIZE_M = 1.7
"""``scale="auto"`` picks the unit that makes the rest skeleton's largest extent nearest this (log ratio)."""

BVH_TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
"""Rows map BVH (x, y, z), Y-up, facing +Z, to Blender (x, y, z), Z-up, facing −Y."""

_AXES = {"X": 0, "Y": 1, "Z": 2}
_CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
END_SUFFIX = "_End"


@dataclass
class Bvh:
    """A parsed BVH file.

    * ``names (N,)``: joint names in file order (parents before children); an
      ``End Site`` is a joint named ``<parent>_End`` without channels.
    * ``parents (N,)`` int, -1 for the root.
    * ``offsets (N, 3)`` metres, BVH axes, relative to the parent.
    * ``channels``: per joint, the channel names in file order.
    * ``channel_start (N,)``: column of each joint's first channel in ``motion``.
    * ``motion (F, C)``: channel values, positions in metres, rotations in degrees.
    * ``frame_time`` seconds; ``scale`` metres per file unit as read.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    channel_start: np.ndarray
    motion: np.ndarray
    frame_time: float
    scale: float = 1.0
    path: str | None = None
    is_end_site: np.ndarray = field(default=None)

    def __post_init__(self):
        if self.is_end_site is None:
            self.is_end_site = np.array([n.endswith(END_SUFFIX) and not c for n, c in zip(self.names, self.channels)])

    @property
    def n_frames(self) -> int:
        return int(self.motion.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(f"{self.path or 'BVH'}: no joint named {name!r}") from None

    def rest_positions(self) -> np.ndarray:
        """Joint positions ``(N, 3)`` metres, BVH axes, with every rotation zero and the root at its offset."""
        pos = np.zeros((len(self.names), 3))
        for j, p in enumerate(self.parents):
            pos[j] = self.offsets[j] + (pos[p] if p >= 0 else 0.0)
        return pos

    def local_rotations(self) -> np.ndarray:
        """Each joint's rotation relative to its parent, ``(F, N, 3, 3)``, from its rotation channels."""
        f, n = self.n_frames, len(self.names)
        rot = np.broadcast_to(np.eye(3), (f, n, 3, 3)).copy()
        for j, chans in enumerate(self.channels):
            start = int(self.channel_start[j])
            for k, name in enumerate(chans):
                if name.endswith("rotation"):
                    rot[:, j] = rot[:, j] @ _axis_rotation(name[0], self.motion[:, start + k])
        return rot

    def local_translations(self) -> np.ndarray:
        """Each joint's origin in its parent's frame, ``(F, N, 3)`` metres: offsets, or position channels."""
        f, n = self.n_frames, len(self.names)
        trans = np.broadcast_to(self.offsets, (f, n, 3)).copy()
        for j, chans in enumerate(self.channels):
            start = int(self.channel_start[j])
            for k, name in enumerate(chans):
                if name.endswith("position"):
                    trans[:, j, _AXES[name[0]]] = self.motion[:, start + k]
        return trans

    def world_transforms(self) -> tuple[np.ndarray, np.ndarray]:
        """``(rotations (F, N, 3, 3), positions (F, N, 3))`` of every joint in the BVH world, metres."""
        local_r = self.local_rotations()
        local_t = self.local_translations()
        world_r = np.empty_like(local_r)
        world_t = np.empty_like(local_t)
        for j, p in enumerate(self.parents):
            if p < 0:
                world_r[:, j] = local_r[:, j]
                world_t[:, j] = local_t[:, j]
            else:
                world_r[:, j] = world_r[:, p] @ local_r[:, j]
                world_t[:, j] = world_t[:, p] + np.einsum("fab,fb->fa", world_r[:, p], local_t[:, j])
        return world_r, world_t

    def world_positions(self, *, blender: bool = False) -> np.ndarray:
        """Joint positions ``(F, N, 3)`` metres: BVH world axes, or Blender world (Z up) when ``blender``."""
        pos = self.world_transforms()[1]
        return pos @ BVH_TO_BLENDER.T if blender else pos


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotations ``(F, 3, 3)`` about the named axis by ``degrees (F,)`` (right-handed)."""
    a = np.radians(degrees)
    c, s = np.cos(a), np.sin(a)
    one, zero = np.ones_like(a), np.zeros_like(a)
    if axis == "X":
        rows = ((one, zero, zero), (zero, c, -s), (zero, s, c))
    elif axis == "Y":
        rows = ((c, zero, s), (zero, one, zero), (-s, zero, c))
    else:
        rows = ((c, -s, zero), (s, c, zero), (zero, zero, one))
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


# ---------------------------------------------------------------- parsing


class _Tokens:
    """Whitespace tokens of the hierarchy with their 1-based line numbers."""

    def __init__(self, path: Path, lines: list[str]):
        self.path = path
        self.items: list[tuple[str, int]] = []
        for number, line in enumerate(lines, start=1):
            for tok in line.split():
                self.items.append((tok, number))
        self.pos = 0

    def error(self, reason: str, line: int | None = None) -> FormatError:
        if line is None:
            line = self.items[min(self.pos, len(self.items) - 1)][1] if self.items else 1
        return FormatError(reason, path=self.path, line=line)

    def next(self, expecting: str) -> tuple[str, int]:
        if self.pos >= len(self.items):
            last = self.items[-1][1] if self.items else 1
            raise FormatError(f"file ends early: expected {expecting} (the file is truncated)",
                              path=self.path, line=last)
        tok = self.items[self.pos]
        self.pos += 1
        return tok

    def expect(self, word: str) -> int:
        tok, line = self.next(repr(word))
        if tok != word:
            raise self.error(f"expected {word!r}, found {tok[:40]!r}", line)
        return line

    def number(self, what: str) -> float:
        tok, line = self.next(what)
        try:
            v = float(tok)
        except ValueError:
            raise self.error(f"{what} must be a number, found {tok[:40]!r}", line) from None
        if not np.isfinite(v):
            raise self.error(f"{what} is {tok!r}; NaN and infinity are not allowed", line)
        return v


def _parse_joint(toks: _Tokens, name: str, name_line: int, parent: int, out: dict, depth: int) -> None:
    if depth > 256:
        raise toks.error("joint hierarchy nested more than 256 deep; the file is not a usable BVH", name_line)
    index = len(out["names"])
    if name in out["names"]:
        raise toks.error(f"joint name {name!r} appears twice; BVH joint names must be unique", name_line)
    out["names"].append(name)
    out["parents"].append(parent)
    out["offsets"].append(None)
    out["channels"].append(())
    toks.expect("{")
    while True:
        tok, line = toks.next("OFFSET, CHANNELS, JOINT, End Site or '}'")
        if tok == "OFFSET":
            out["offsets"][index] = [toks.number(f"OFFSET of {name}") for _ in range(3)]
        elif tok == "CHANNELS":
            count_tok, cline = toks.next(f"channel count of {name}")
            if not count_tok.isdigit() or not 0 <= int(count_tok) <= 6:
                raise toks.error(f"CHANNELS of {name}: count must be 0..6, found {count_tok[:40]!r}", cline)
            chans = []
            for _ in range(int(count_tok)):
                ch, chline = toks.next(f"a channel name of {name}")
                if ch not in _CHANNEL_NAMES:
                    raise toks.error(f"CHANNELS of {name}: unknown channel {ch[:40]!r}; "
                                     f"expected one of {', '.join(_CHANNEL_NAMES)}", chline)
                if ch in chans:
                    raise toks.error(f"CHANNELS of {name}: {ch} listed twice", chline)
                chans.append(ch)
            out["channels"][index] = tuple(chans)
        elif tok == "JOINT":
            child, child_line = toks.next("a joint name after JOINT")
            _parse_joint(toks, child, child_line, index, out, depth + 1)
        elif tok == "End":
            toks.expect("Site")
            out["names"].append(name + END_SUFFIX)
            out["parents"].append(index)
            out["channels"].append(())
            toks.expect("{")
            toks.expect("OFFSET")
            out["offsets"].append([toks.number(f"End Site OFFSET of {name}") for _ in range(3)])
            toks.expect("}")
        elif tok == "}":
            if out["offsets"][index] is None:
                raise toks.error(f"joint {name} has no OFFSET", line)
            return
        else:
            raise toks.error(f"unexpected {tok[:40]!r} inside joint {name}", line)


def _parse_scale(scale, rest_extent: float, path: Path) -> float:
    """Metres per file unit from ``scale`` ("auto", a unit name or a positive number)."""
    if isinstance(scale, str):
        if scale == "auto":
            if not rest_extent > 0:
                raise FormatError("cannot guess the units: the rest skeleton has no extent; pass scale=",
                                  path=path)
            names = list(UNITS_M)
            errors = [abs(np.log(rest_extent * UNITS_M[n] / TYPICAL_BODY_SIZE_M)) for n in names]
            return UNITS_M[names[int(np.argmin(errors))]]
        if scale in UNITS_M:
            return UNITS_M[scale]
        raise ConfigError(f"scale {scale!r} is not understood; use 'auto', one of {', '.join(UNITS_M)} "
                          "or metres per unit as a number")
    try:
        value = float(scale)
    except (TypeError, ValueError):
        raise ConfigError(f"scale {scale!r} must be 'auto', a unit name or a number") from None
    if not np.isfinite(value) or value <= 0:
        raise ConfigError(f"scale {scale!r} must be a positive finite number of metres per unit")
    return value


def read_bvh(path: str | os.PathLike, *, scale: str | float = "auto") -> Bvh:
    """Parse a BVH file; positions come out in metres (``scale``: see the module docstring).

    Raises ``FormatError`` naming the file and line for anything malformed.
    """
    path = Path(path)
    text = read_text(path, what="BVH")
    lines = text.split("\n")
    motion_line = next((i for i, ln in enumerate(lines) if ln.strip() == "MOTION"), None)
    if motion_line is None:
        first = next((ln.strip() for ln in lines if ln.strip()), "")
        if first != "HIERARCHY":
            raise FormatError(f"not a BVH file: expected 'HIERARCHY' first, found {first[:40]!r}", path=path, line=1)
        last = max(i for i, ln in enumerate(lines, start=1) if ln.strip())
        raise FormatError("no MOTION section: the file is truncated or not a BVH file", path=path, line=last)
    toks = _Tokens(path, lines[:motion_line])
    toks.expect("HIERARCHY")
    toks.expect("ROOT")
    root, root_line = toks.next("the root joint's name")
    out: dict = {"names": [], "parents": [], "offsets": [], "channels": []}
    _parse_joint(toks, root, root_line, -1, out, 0)
    if toks.pos < len(toks.items):
        tok, line = toks.items[toks.pos]
        raise toks.error(f"unexpected {tok[:40]!r} after the root joint (one ROOT per file is supported)", line)

    channels = tuple(out["channels"])
    starts = np.cumsum([0] + [len(c) for c in channels])
    n_channels = int(starts[-1])
    frames, frame_time, rows_from = _parse_motion_header(path, lines, motion_line)
    motion = _parse_motion_rows(path, lines, rows_from, frames, n_channels)

    offsets_units = np.array(out["offsets"], dtype=np.float64)
    rest = Bvh(tuple(out["names"]), np.array(out["parents"]), offsets_units, channels,
               starts[:-1].astype(np.intp), np.zeros((0, n_channels)), frame_time)
    extent = float(np.ptp(rest.rest_positions(), axis=0).max()) if len(rest.names) > 1 else 0.0
    metres = _parse_scale(scale, extent, path)
    motion = motion.copy()
    for j, chans in enumerate(channels):
        for k, name in enumerate(chans):
            if name.endswith("position"):
                motion[:, starts[j] + k] *= metres
    return Bvh(rest.names, rest.parents, offsets_units * metres, channels, rest.channel_start, motion,
               frame_time, metres, str(path))


def _parse_motion_header(path: Path, lines: list[str], motion_line: int) -> tuple[int, float, int]:
    """``(frame count, frame time in s, index of the first data line)`` after ``MOTION``."""
    found: dict[str, tuple[str, int]] = {}
    i = motion_line + 1
    while i < len(lines) and len(found) < 2:
        ln = lines[i].strip()
        i += 1
        if not ln:
            continue
        if ln.startswith("Frames:"):
            found["frames"] = (ln[len("Frames:"):].strip(), i)
        elif ln.startswith("Frame Time:"):
            found["time"] = (ln[len("Frame Time:"):].strip(), i)
        else:
            want = "'Frames:'" if "frames" not in found else "'Frame Time:'"
            raise FormatError(f"expected {want} after MOTION, found {ln[:40]!r}", path=path, line=i)
    if len(found) < 2:
        raise FormatError("file ends early: MOTION needs 'Frames:' and 'Frame Time:' (the file is truncated)",
                          path=path, line=len(lines))
    tok, line = found["frames"]
    if not tok.isdigit():
        raise FormatError(f"Frames: must be a whole number, found {tok[:40]!r}", path=path, line=line)
    tok_t, line_t = found["time"]
    try:
        frame_time = float(tok_t)
    except ValueError:
        raise FormatError(f"Frame Time: must be a number of seconds, found {tok_t[:40]!r}",
                          path=path, line=line_t) from None
    if not np.isfinite(frame_time) or frame_time <= 0:
        raise FormatError(f"Frame Time: {tok_t} must be a positive number of seconds", path=path, line=line_t)
    return int(tok), frame_time, i


def _parse_motion_rows(path: Path, lines: list[str], first: int, frames: int, n_channels: int) -> np.ndarray:
    """The ``(frames, n_channels)`` channel table; errors name the offending line."""
    numbered = [(k + 1, ln) for k, ln in enumerate(lines[first:], start=first) if ln.strip()]
    if len(numbered) < frames:
        last = numbered[-1][0] if numbered else first
        raise FormatError(f"Frames: says {frames} but only {len(numbered)} rows follow (the file is truncated)",
                          path=path, line=last)
    if len(numbered) > frames:
        raise FormatError(f"Frames: says {frames} but more rows follow; extra row here",
                          path=path, line=numbered[frames][0])
    if frames == 0:
        return np.zeros((0, n_channels))
    try:
        values = np.array(" ".join(ln for _, ln in numbered).split(), dtype=np.float64)
        ok = values.size == frames * n_channels and np.isfinite(values).all()
    except ValueError:
        ok = False
    if ok:
        return values.reshape(frames, n_channels)
    for number, ln in numbered:  # locate the first bad row
        toks = ln.split()
        if len(toks) != n_channels:
            raise FormatError(f"motion row has {len(toks)} values; the hierarchy declares {n_channels} channels",
                              path=path, line=number)
        for k, t in enumerate(toks):
            try:
                v = float(t)
            except ValueError:
                raise FormatError(f"motion value {k + 1} is not a number ({t[:40]!r})", path=path,
                                  line=number) from None
            if not np.isfinite(v):
                raise FormatError(f"motion value {k + 1} is {t!r}; NaN and infinity are not allowed",
                                  path=path, line=number)
    raise FormatError("motion table could not be read", path=path)  # pragma: no cover - rows checked above


# ---------------------------------------------------------------- writing


def write_bvh(path: str | os.PathLike, bvh: Bvh, *, scale: float | None = None) -> Path:
    """Write ``bvh`` as a BVH file (atomically), in units of ``scale`` metres (default: the scale it was read in).

    The hierarchy, channel orders and rotations are written as they are, so
    ``read_bvh(write_bvh(p, b), scale=b.scale)`` gives ``b`` back to print precision (6 decimals).
    """
    unit = bvh.scale if scale is None else float(scale)
    if not np.isfinite(unit) or unit <= 0:
        raise ConfigError(f"scale {scale!r} must be a positive number of metres per unit")
    children: dict[int, list[int]] = {}
    for j, p in enumerate(bvh.parents):
        children.setdefault(int(p), []).append(j)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        off = " ".join(f"{v / unit:.6f}" for v in bvh.offsets[j])
        if bvh.is_end_site[j]:
            out.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {off}", f"{pad}}}"])
            return
        out.append(f"{pad}{'ROOT' if bvh.parents[j] < 0 else 'JOINT'} {bvh.names[j]}")
        out.append(f"{pad}{{")
        out.append(f"{pad}\tOFFSET {off}")
        out.append(f"{pad}\tCHANNELS {len(bvh.channels[j])}" + "".join(" " + c for c in bvh.channels[j]))
        for c in children.get(j, []):
            emit(c, depth + 1)
        out.append(f"{pad}}}")

    for root in children.get(-1, []):
        emit(root, 0)
    motion = bvh.motion.copy()
    for j, chans in enumerate(bvh.channels):
        for k, name in enumerate(chans):
            if name.endswith("position"):
                motion[:, bvh.channel_start[j] + k] /= unit
    out += ["MOTION", f"Frames: {bvh.n_frames}", f"Frame Time: {bvh.frame_time:.7f}"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in motion]
    return atomic_write_text(path, "\n".join(out) + "\n")


# ---------------------------------------------------------------- Kinect v2 mapping

# Each Kinect v2 joint from CMU joints, first name found wins. Two naming
# schemes occur: the ASF names kept by bvh11/131_03 (LeftHip = femur, LeftShoulder
# = humerus, LeftCollar = clavicle) and the MotionBuilder names of the cgspeed
# conversion/13_29 (LeftUpLeg = femur, LeftArm = humerus, LeftShoulder = clavicle),
# so the more specific names are tried first. A tuple averages its joints;
# "X_End" is X's End Site.
_KINECT_FROM_CMU: dict[str, tuple[tuple[str, ...], ...]] = {
    "SpineBase": (("LeftUpLeg", "RightUpLeg"), ("LeftHip", "RightHip")),
    "SpineMid": (("Spine",), ("Chest",)),
    "SpineShoulder": (("Neck",), ("lowerneck",)),
    "Neck": (("Neck1",), ("Neck",)),
    "Head": (("Head", "Head_End"),),
    "ShoulderLeft": (("LeftArm",), ("LeftShoulder",)),
    "ElbowLeft": (("LeftForeArm",), ("LeftElbow",)),
    "WristLeft": (("LeftWrist",), ("LeftHand",)),
    "HandLeft": (("LFingers",), ("LeftHandIndex1",)),
    "HandTipLeft": (("LFingers_End",), ("LeftHandIndex1_End",)),
    "ThumbLeft": (("LThumb_End",),),
    "HipLeft": (("LeftUpLeg",), ("LeftHip",)),
    "KneeLeft": (("LeftLeg",), ("LeftKnee",)),
    "AnkleLeft": (("LeftFoot",), ("LeftAnkle",)),
    "FootLeft": (("LeftToeBase",), ("LeftToe",)),
}
for _name in list(_KINECT_FROM_CMU):
    if "Left" in _name:
        _KINECT_FROM_CMU[_name.replace("Left", "Right")] = tuple(
            tuple(n.replace("Left", "Right").replace("LFingers", "RFingers").replace("LThumb", "RThumb")
                  for n in alt) for alt in _KINECT_FROM_CMU[_name])
# The MotionBuilder scheme's "Neck" is the lower neck; in the ASF scheme it is the upper one.
# SpineShoulder tries "Neck" first only when "Neck1" exists (checked in kinect_joint_map).


def kinect_joint_map(bvh: Bvh) -> list[tuple[int, ...]]:
    """For each Kinect v2 joint (canonical order), the BVH joint indices averaged into it."""
    names = set(bvh.names)
    mapping: list[tuple[int, ...]] = []
    for kinect in KINECT_V2.joints:
        alternatives = _KINECT_FROM_CMU[kinect]
        if kinect == "SpineShoulder" and "Neck1" not in names:
            alternatives = tuple(a for a in alternatives if a != ("Neck",))
        for alt in alternatives:
            if all(n in names for n in alt):
                mapping.append(tuple(bvh.names.index(n) for n in alt))
                break
        else:
            tried = " or ".join("+".join(a) for a in alternatives)
            raise FormatError(f"no BVH joint for Kinect {kinect} (tried {tried}); only CMU-style skeletons "
                              "are mapped onto Kinect joints", path=bvh.path)
    return mapping


def kinect_positions(bvh: Bvh) -> np.ndarray:
    """Kinect v2 joint positions ``(F, 25, 3)`` metres in Blender world axes from the BVH's joints."""
    world = bvh.world_positions(blender=True)
    out = np.empty((bvh.n_frames, NUM_JOINTS, 3))
    for k, sources in enumerate(kinect_joint_map(bvh)):
        out[:, k] = world[:, list(sources)].mean(axis=1)
    return out


def bvh_to_take(path: str | os.PathLike, *, scale: str | float = "auto", body_id: str = "0") -> Take:
    """The mocap as a ground-truth take: Blender world, metres, Kinect v2 joints, every joint tracked.

    The header says ``space="blender_world"``, ``swaps_when_back_facing=False``
    and ``fps`` the file's frame rate; ``meta`` records the file, the scale used
    and which BVH joints make each Kinect joint.
    """
    bvh = read_bvh(path, scale=scale)
    positions = kinect_positions(bvh)
    mapping = kinect_joint_map(bvh)
    header = TakeHeader(
        joint_set=KINECT_V2.name, fps=bvh.fps, source=f"bvh:{Path(path).name}", space="blender_world",
        swaps_when_back_facing=False,
        meta={"bvh": Path(path).name, "scale_m_per_unit": bvh.scale,
              "joint_map": {KINECT_V2.joints[k]: [bvh.names[i] for i in src] for k, src in enumerate(mapping)}},
    )
    states = np.full(NUM_JOINTS, TRACKED, dtype=np.int8)
    frames = [Frame(t=i * bvh.frame_time, seq=i,
                    bodies=[Body(id=body_id, positions=positions[i], states=states.copy())])
              for i in range(bvh.n_frames)]
    return Take(header, frames)



def simulate_bvh(
    bvh_path: str | os.PathLike,
    *,
    camera_yaw_deg: float = 0.0,
    camera_distance: float = 3.0,
    camera_height: float = 0.8,
    camera_tilt_deg: float = 0.0,
    seed: int = 0,
    noise: bool = True,
    swap_angle_deg: float | None = None,
    fps: float = KINECT_FPS,
    scale: str | float = "auto",
    faults: Sequence[str] = (),
) -> tuple[Take, dict]:
    """Read a BVH file as ground truth (``bvh_to_take``) and simulate a Kinect v2 viewing it.

    Returns ``(take, truth)``; every option is ``core.simulator.simulate_take``'s, ``scale`` is the BVH's units.
    """
    truth_take = bvh_to_take(bvh_path, scale=scale)
    return simulate_take(truth_take, camera_yaw_deg=camera_yaw_deg, camera_distance=camera_distance,
                         camera_height=camera_height, camera_tilt_deg=camera_tilt_deg, seed=seed, noise=noise,
                         swap_angle_deg=swap_angle_deg, fps=fps, faults=faults)


__all__ = ["Bvh", "read_bvh", "write_bvh", "bvh_to_take", "kinect_positions", "kinect_joint_map",
           "CMU_UNIT_M", "UNITS_M", "BVH_TO_BLENDER", "simulate_bvh"]
