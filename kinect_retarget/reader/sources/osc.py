"""The ``osc`` source: skeletons sent over OSC/UDP by Delicode NI mate or OSCeleton.

Understood (datagrams parsed with python-osc; bundles are unpacked):

* **NI mate** "Basic" / "Basic + orientation": one message per joint, address = the joint
  name (``/Left_Shoulder``, ``Right_Hand``, ``/skeleton_left_hand`` …) with ``x y z`` or
  ``x y z qw qx qy qz``; several users carry a number (``Right_Hand_1``, ``/skeleton_1_left_hand``;
  none = user 0); ``/NI_mate_sync`` ends a frame. Axes: NI mate's frame is Kinect camera space
  turned 180° about +Y, so ``(x, y, z) → (−x, y, −z)`` (as Delicode's own Blender add-on maps it;
  not yet checked against a running NI mate).
* **OSCeleton** ``/joint`` (``s i f f f`` = name, user, x, y, z, optionally a confidence float;
  also the OSCeleton-KinectSDK form ``s i i f f f f d`` = name, sensor, user, x, y, z,
  confidence, time, and Nuitrack's ``i s f f f``), ``/new_user i``, ``/lost_user i``. Run
  OSCeleton with real-world coordinates in millimetres (its default 0–1 screen coordinates are
  not 3-D); ``--osc-scale`` converts to metres (0.001 by default in this mode).
  There is no frame marker: a frame ends when a joint repeats for a user, or after
  ``--frame-gap`` seconds of silence.

Joint names map onto the chosen joint set (``openni_15`` by default, or ``kinect_v2``) by
their words, whatever the spelling: ``l_shoulder``, ``Left_Shoulder``, ``ShoulderLeft`` and
``shoulder_left`` are one joint. Unknown addresses and joints are counted and ignored;
addresses starting with ``@`` or ``?`` (expressions NI mate's add-on would execute) are
ignored — nothing that arrives is ever executed.
"""

from __future__ import annotations

import argparse
import math
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from ...core.skeleton import INFERRED, NOT_TRACKED, TRACKED, Body, Frame, TakeHeader, joint_set
from ...errors import ConfigError, DeviceError
from .base import Source

DEFAULT_PORTS = {"nimate": 7000, "osceleton": 7110, "auto": 7000}
SCALES = {"nimate": 1.0, "osceleton": 0.001}
MAX_DATAGRAM = 65535

_SIDES = {"l": "left", "left": "left", "r": "right", "right": "right"}
# Words that name the same joint in different tools' vocabularies, by joint set.
_ALIASES = {
    "openni_15": {"spinemid": "torso", "spine": "torso", "spineshoulder": "neck", "shouldercenter": "neck"},
    "kinect_v2": {"torso": "spinemid", "spine": "spinemid", "pelvis": "spinebase", "hipcenter": "spinebase",
                  "shouldercenter": "spineshoulder", "collar": "spineshoulder"},
}


def joint_key(name: str) -> tuple[str, str] | None:
    """``(part, side)`` for a joint name in any common spelling; None for an empty name.

    >>> joint_key("l_shoulder"), joint_key("ShoulderLeft"), joint_key("Left_Hand")
    (('shoulder', 'left'), ('shoulder', 'left'), ('hand', 'left'))
    """
    words = [w.lower() for w in re.split(r"[^A-Za-z0-9]+|(?<=[a-z])(?=[A-Z])", name) if w]
    side = ""
    rest = []
    for i, w in enumerate(words):
        if w in ("left", "right") or (w in ("l", "r") and i == 0):
            side = _SIDES[w]
        else:
            rest.append(w)
    if not rest:
        return None
    return "".join(rest), side


def _joint_lookup(set_name: str) -> dict[tuple[str, str], int]:
    js = joint_set(set_name)
    table = {}
    for i, name in enumerate(js.joints):
        key = joint_key(name)
        table[key] = i
    for alias, part in _ALIASES.get(set_name, {}).items():
        if (part, "") in table:
            table.setdefault((alias, ""), table[(part, "")])
    return table


@dataclass
class _UserFrame:
    positions: np.ndarray
    states: np.ndarray
    orientations: np.ndarray | None = None
    seen: set = field(default_factory=set)


class OscSource(Source):
    """A UDP socket on 127.0.0.1 (by default) that assembles OSC joint messages into frames."""

    name = "osc"

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
        parser.add_argument("--port", type=int, default=None,
                            help="UDP port (default 7000 for NI mate and auto, 7110 for OSCeleton)")
        parser.add_argument("--osc-format", choices=("auto", "nimate", "osceleton"), default="auto",
                            help="message layout; auto tells them apart by address")
        parser.add_argument("--joint-set", choices=("openni_15", "kinect_v2"), default="openni_15",
                            help="joint set the names map onto (default openni_15, NI mate's and OSCeleton's 15)")
        parser.add_argument("--osc-scale", type=float, default=None,
                            help="metres per incoming unit (default 1 for NI mate, 0.001 for OSCeleton's mm)")
        parser.add_argument("--fps", type=float, default=30.0, help="nominal frame rate for the header (default 30)")
        parser.add_argument("--frame-gap", type=float, default=0.05,
                            help="seconds of silence that end a frame when no sync marker arrives (default 0.05)")
        parser.add_argument("--swaps", dest="swaps", action="store_true", default=True,
                            help="the tracker reports left/right swapped when the back faces it (default)")
        parser.add_argument("--no-swaps", dest="swaps", action="store_false",
                            help="the tracker's left/right labels are always anatomical")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        self.format = args.osc_format
        self.port = DEFAULT_PORTS[self.format] if args.port is None else int(args.port)
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be 0..65535, got {self.port}")
        if args.osc_scale is not None and not (math.isfinite(args.osc_scale) and args.osc_scale > 0):
            raise ConfigError(f"--osc-scale must be a positive number, got {args.osc_scale}")
        if not (math.isfinite(args.fps) and args.fps > 0):
            raise ConfigError(f"--fps must be a positive number, got {args.fps}")
        if not (math.isfinite(args.frame_gap) and args.frame_gap > 0):
            raise ConfigError(f"--frame-gap must be a positive number of seconds, got {args.frame_gap}")
        self.host = args.host
        self.joint_set = joint_set(args.joint_set)
        self.lookup = _joint_lookup(self.joint_set.name)
        self.frame_gap = float(args.frame_gap)
        self._scale_override = args.osc_scale
        self._sock: socket.socket | None = None
        self._closed = threading.Event()
        self._users: dict[str, _UserFrame] = {}
        self._seq = 0
        self._t0 = 0.0
        self.counts = {"datagrams": 0, "messages": 0, "joints": 0, "frames": 0, "unknown_addresses": 0,
                       "unknown_joints": 0, "ignored_expressions": 0, "malformed": 0, "users_lost": 0}
        self.unknown_examples: list[str] = []

    # ---------------------------------------------------------------- Source

    def open(self) -> TakeHeader:
        try:
            from pythonosc.osc_packet import OscPacket  # noqa: F401  (fail early, with a clear message)
        except ImportError:
            raise DeviceError("the osc source needs the python-osc package; reinstall the add-on "
                              "(its wheels carry it) or pip install python-osc") from None
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as e:
            sock.close()
            raise DeviceError(f"cannot listen for OSC on {self.host}:{self.port} ({e.strerror or e}); "
                              "is another program (NI mate's own add-on?) using that port?") from None
        sock.settimeout(self.frame_gap)
        self._sock = sock
        self.port = sock.getsockname()[1]
        self._t0 = time.monotonic()
        return TakeHeader(joint_set=self.joint_set.name, fps=float(self.args.fps), source=f"osc:{self.format}",
                          space="kinect_camera", swaps_when_back_facing=bool(self.args.swaps),
                          meta={"osc": {"host": self.host, "port": self.port, "format": self.format}})

    def frames(self) -> Iterator[Frame]:
        from pythonosc.osc_packet import OscPacket, ParseError

        sock = self._sock
        while not self._closed.is_set():
            try:
                data = sock.recv(MAX_DATAGRAM)
            except socket.timeout:
                frame = self._flush()
                if frame is not None:
                    yield frame
                continue
            except OSError:
                return  # closed from another thread
            self.counts["datagrams"] += 1
            if data[:1] in (b"@", b"?"):
                self.counts["messages"] += 1
                self.counts["ignored_expressions"] += 1
                continue
            try:
                packet = OscPacket(with_leading_slash(data))
            except (ParseError, ValueError, IndexError, TypeError):
                self.counts["malformed"] += 1
                continue
            for timed in packet.messages:
                msg = timed.message
                for frame in self._handle(msg.address, list(msg.params)):
                    yield frame

    def stats(self) -> dict:
        return {**self.counts, "port": self.port, "unknown_examples": self.unknown_examples[:10]}

    def close(self) -> None:
        self._closed.set()
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass

    # ---------------------------------------------------------------- messages

    def _handle(self, address: str, params: list) -> list[Frame]:
        """Frames completed by one message (usually none)."""
        self.counts["messages"] += 1
        bare = address.lstrip("/")
        if bare.startswith(("@", "?")) or address.startswith(("@", "?")):
            self.counts["ignored_expressions"] += 1
            return []
        lowered = bare.lower()
        if lowered == "ni_mate_sync":
            frame = self._flush()
            return [] if frame is None else [frame]
        if lowered in ("joint", "osceleton2/joint") and self.format in ("auto", "osceleton"):
            return self._osceleton_joint(params)
        if lowered in ("new_user", "new_skel"):
            return []
        if lowered == "lost_user":
            if not (params and isinstance(params[0], int)):
                return self._malformed()
            self.counts["users_lost"] += 1
            # The user's joints already here are their last pose: finish that frame first.
            frame = self._flush() if str(params[0]) in self._users else None
            return [] if frame is None else [frame]
        if self.format in ("auto", "nimate"):
            return self._nimate_joint(bare, params)
        return self._unknown(address)

    def _unknown(self, address: str) -> list[Frame]:
        self.counts["unknown_addresses"] += 1
        if len(self.unknown_examples) < 10 and address not in self.unknown_examples:
            self.unknown_examples.append(address[:80])
        return []

    def _nimate_joint(self, bare: str, params: list) -> list[Frame]:
        if len(params) not in (3, 7) or not all(_is_number(v) for v in params):
            return self._unknown("/" + bare)
        words = [w for w in re.split(r"[_/]+", bare) if w]
        user = "0"
        name_words = []
        for w in words:
            if w.isdigit():
                user = str(int(w))
            elif w.lower() != "skeleton":
                name_words.append(w)
        index = self._index("_".join(name_words))
        if index is None:
            return self._unknown("/" + bare)
        x, y, z = (float(v) for v in params[:3])
        scale = self._scale("nimate")
        position = (-x * scale, y * scale, -z * scale)
        orientation = None
        if len(params) == 7:
            w, qx, qy, qz = (float(v) for v in params[3:])
            # The same 180° turn about +Y applied to the rotation: q -> r q r^-1, r = (0, 0, 1, 0).
            orientation = (w, -qx, qy, -qz)
        return self._store(user, index, position, TRACKED, orientation)

    def _osceleton_joint(self, params: list) -> list[Frame]:
        names = [i for i, v in enumerate(params) if isinstance(v, str)]
        if len(names) != 1:
            return self._malformed()
        name_at = names[0]
        ints = [v for v in params[:name_at + 3] if isinstance(v, int) and not isinstance(v, bool)]
        floats = [float(v) for v in params if isinstance(v, float)]
        if not ints or len(floats) < 3:
            return self._malformed()
        # "s i f f f [f]": user after the name; "s i i f f f f d": sensor, then user; "i s f f f": user first.
        user = str(ints[-1])
        index = self._index(params[name_at])
        if index is None:
            self.counts["unknown_joints"] += 1
            return []
        scale = self._scale("osceleton")
        position = tuple(c * scale for c in floats[:3])
        state = TRACKED
        if len(floats) >= 4 and 0.0 <= floats[3] <= 1.0:
            state = TRACKED if floats[3] >= 0.5 else (INFERRED if floats[3] > 0 else NOT_TRACKED)
        return self._store(user, index, position, state, None)

    def _malformed(self) -> list[Frame]:
        self.counts["malformed"] += 1
        return []

    def _scale(self, fmt: str) -> float:
        return self._scale_override if self._scale_override is not None else SCALES[fmt]

    def _index(self, name: str) -> int | None:
        key = joint_key(name)
        if key is None:
            return None
        return self.lookup.get(key)

    def _store(self, user: str, index: int, position, state: int, orientation) -> list[Frame]:
        done = []
        pending = self._users.get(user)
        if pending is not None and index in pending.seen:
            done_frame = self._flush()  # this user's joint repeats: the previous frame is complete
            if done_frame is not None:
                done.append(done_frame)
            pending = None
        if pending is None:
            n = len(self.joint_set)
            pending = _UserFrame(positions=np.full((n, 3), np.nan), states=np.zeros(n, dtype=np.int8))
            self._users[user] = pending
        if not all(math.isfinite(c) for c in position):
            state = NOT_TRACKED
        else:
            pending.positions[index] = position
        pending.states[index] = state
        if orientation is not None and all(math.isfinite(c) for c in orientation):
            if pending.orientations is None:
                pending.orientations = np.full((len(self.joint_set), 4), np.nan)
            pending.orientations[index] = orientation
        pending.seen.add(index)
        self.counts["joints"] += 1
        return done

    def _flush(self) -> Frame | None:
        """The frame of every user with at least one joint since the last one; None if there is none."""
        users = {u: f for u, f in self._users.items() if f.seen}
        self._users = {}
        if not users:
            return None
        bodies = [Body(id=u, positions=f.positions, states=f.states, orientations=f.orientations)
                  for u, f in sorted(users.items(), key=lambda kv: _user_order(kv[0]))]
        frame = Frame(t=time.monotonic() - self._t0, seq=self._seq, bodies=bodies)
        self._seq += 1
        self.counts["frames"] += 1
        return frame


def with_leading_slash(data: bytes) -> bytes:
    """The datagram with ``/`` before its address (NI mate may send ``Right_Hand``; python-osc
    accepts only ``/…``): the address is re-padded to OSC's 4-byte boundary, the rest kept."""
    if data[:1] in (b"/", b"#") or b"\0" not in data:
        return data
    end = data.index(b"\0")
    rest = data[(end + 4) // 4 * 4:]
    address = b"/" + data[:end]
    return address + b"\0" * (4 - len(address) % 4) + rest


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _user_order(user: str):
    return (0, int(user)) if user.isdigit() else (1, user)


SOURCE = OscSource
