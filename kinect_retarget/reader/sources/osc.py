"""The ``osc`` source: skeletons sent over OSC/UDP by NI mate, OSCeleton, the Kinect SDK bridges,
KinectV2-OSC or Nuitrack.

Each sender has a profile (``osc_profiles.PROFILES``, table and evidence in docs/DEVICES.md):
its addresses, type tags, units, axes, confidence values and frame end, read from the sender's
own source. ``--osc-format auto`` (the default) recognises the sender from the first message it
understands, and says which one it chose in a ``status`` line and in ``stats``; senders that look
the same on the wire are named there with the setting that tells them apart.

Frames: NI mate ends a frame with ``/NI_mate_sync``; OSCeleton and Nuitrack send one bundle per
user, KinectV2-OSC ends a body with ``/bodies/<id>/hands/Right`` and the SDK bridges with the
last joint they send (``r_foot``). A frame is written once every user of the previous frame has
ended; otherwise when a user's joint repeats, or after ``--frame-gap`` seconds of silence.

Joint names map onto the joint set by their words, whatever the spelling: ``l_shoulder``,
``Left_Shoulder``, ``ShoulderLeft`` and ``shoulder_left`` are one joint. Nothing that arrives
is ever executed: addresses starting with ``@`` or ``?`` (expressions NI mate's own add-on
would run) are counted and ignored. Every datagram that adds nothing (malformed, unknown,
oversize, non-finite values, users beyond ``--max-users``) is counted in ``rejected`` and by
kind; the first unknown address, its type tags and the profile it nearly fits are in ``stats``
and in one ``status`` line.
"""

from __future__ import annotations

import argparse
import logging
import math
import re
import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

try:  # python-osc comes with the add-on's wheels; without it the source says so when it opens
    from pythonosc.osc_packet import OscPacket, ParseError
except ImportError:
    OscPacket = ParseError = None

from ...core.skeleton import TRACKED, Body, Frame, TakeHeader, joint_set
from ...errors import ConfigError, DeviceError
from .base import Source
from .osc_profiles import (AUTO_JOINT_SET, OSCELETON_NORMALISED_Z_MAX, PROFILES, STATE_WORDS, confidence_state,
                           osceleton_denormalise, projective_to_camera)

FORMATS = ("auto", *PROFILES)
MAX_UDP = 65536
DEFAULT_MAX_DATAGRAM = 16384
"""Bytes; the largest sender datagram is one OSCeleton/Nuitrack bundle of one user (about 2.5 kB with orientations)."""
DEFAULT_MAX_USERS = 6
MAX_USER_DIGITS = 20
"""A user number longer than this (a 64-bit tracking id has 20 digits) is malformed, not a user."""
MAX_COORDINATE_M = 100.0
"""A joint farther than this from the sensor is not a body: dropped, counted as ``out_of_range``."""
RECV_BUFFER_BYTES = 4 << 20
BUNDLED = ("osceleton", "nuitrack")
"""Senders that put one user's joints of one frame into one bundle: its end ends that user."""

_SIDES = {"l": "left", "left": "left", "r": "right", "right": "right"}
# Words that name the same joint in different tools' vocabularies, by joint set.
_ALIASES = {
    "openni_15": {"spinemid": "torso", "spine": "torso", "spineshoulder": "neck", "shouldercenter": "neck"},
    "kinect_v2": {"torso": "spinemid", "spine": "spinemid", "pelvis": "spinebase", "hipcenter": "spinebase",
                  "shouldercenter": "spineshoulder", "collar": "spineshoulder", "waist": "spinebase"},
    "kinect_v1": {"torso": "spine", "spinemid": "spine", "spinebase": "hipcenter", "waist": "hipcenter",
                  "spineshoulder": "shouldercenter", "neck": "shouldercenter"},
}
_BODIES = re.compile(r"^bodies/([0-9]{1,20})/(joints|hands)/([A-Za-z]{1,40})$")
_QUARTZ = re.compile(r"^joint/[A-Za-z_]+/[0-9]+$")


def joint_key(name: str) -> tuple[str, str] | None:
    """``(part, side)`` for a joint name in any common spelling; None for an empty name.

    >>> joint_key("l_shoulder"), joint_key("ShoulderLeft"), joint_key("Left_Hand")
    (('shoulder', 'left'), ('shoulder', 'left'), ('hand', 'left'))
    """
    words = [w.lower() for w in re.split(r"[^A-Za-z0-9]+|(?<=[a-z])(?=[A-Z])", name[:80]) if w]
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
        table[joint_key(name)] = i
    for alias, part in _ALIASES.get(set_name, {}).items():
        if (part, "") in table:
            table.setdefault((alias, ""), table[(part, "")])
    return table


@dataclass
class Joint:
    """One decoded joint: Kinect camera space metres."""

    user: str
    name: str
    position: tuple
    state: int
    orientation: tuple | None = None


@dataclass
class Decoded:
    """What one message means: joints, a user's end, a frame end, a lost user; an empty one is an event
    (``/new_user`` …) that changes nothing here."""

    joints: list = field(default_factory=list)
    user_end: str | None = None
    frame_end: bool = False
    lost_user: str | None = None
    rejected: str | None = None
    """The counter to bump when the message adds nothing (``unknown_addresses``, ``malformed`` …)."""


@dataclass
class _UserFrame:
    positions: np.ndarray
    states: np.ndarray
    orientations: np.ndarray | None = None
    seen: set = field(default_factory=set)
    ended: bool = False


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _user_id(text: str) -> str | None:
    return str(int(text)) if text.isdigit() and len(text) <= MAX_USER_DIGITS else None


def _osc_string_end(dgram: bytes, start: int) -> int:
    end = dgram.find(b"\0", start)
    if end < 0:
        raise ValueError("OSC string without its terminating zero")
    return (end + 4) // 4 * 4


_ARG_BYTES = {"i": 4, "f": 4, "r": 4, "m": 4, "c": 4, "d": 8, "h": 8, "t": 8, "T": 0, "F": 0, "N": 0, "I": 0,
              "[": 0, "]": 0}


def _type_tag(dgram: bytes) -> str:
    """The type tags of one OSC message exactly as sent; ``ValueError`` unless the arguments fill the
    message to its last byte (python-osc reads a cut-off float as if it were whole, and hands back
    ``f`` and ``d`` alike as float)."""
    index = _osc_string_end(dgram, 0)
    if index > len(dgram):
        raise ValueError("OSC address without its padding")
    if index == len(dgram):
        return ""
    tag_end = _osc_string_end(dgram, index)
    tags = dgram[index:dgram.index(b"\0", index)].decode("ascii")
    if not tags.startswith(","):
        raise ValueError("OSC type tags must start with a comma")
    tags = tags[1:]
    index = tag_end
    for tag in tags:
        if tag == "s" or tag == "S":
            index = _osc_string_end(dgram, index)
        elif tag == "b":
            size = int.from_bytes(dgram[index:index + 4], "big")
            index += 4 + (size + 3) // 4 * 4
        elif tag in _ARG_BYTES:
            index += _ARG_BYTES[tag]
        else:
            raise ValueError(f"OSC type tag {tag!r} is not one a skeleton sender uses")
        if index > len(dgram):
            raise ValueError("OSC message shorter than its type tags say")
    if index != len(dgram):
        raise ValueError("OSC message longer than its type tags say")
    return tags[:40]


def recognise(address: str, tags: str, known_joint: Callable[[str], bool]) -> tuple[str, str] | None:
    """``(profile key, why)`` for the first message of an unknown sender; None if no profile claims it.

    ``known_joint(name)`` says whether a bare NI mate-style address names a joint of the joint set
    (so a stray ``/volume ,fff`` does not pass for NI mate)."""
    bare = address.lstrip("/")
    if bare == "osceleton2/joint" and tags == "siiffffd":
        return "osceleton_kinectsdk2", "/osceleton2/joint ,siiffffd"
    if _BODIES.match(bare):
        return "kinectv2osc", "/bodies/<id>/… addresses"
    if bare == "joint":
        if tags == "siiffffd":
            return "osceleton_kinectsdk", "/joint ,siiffffd"
        if tags in ("sifff", "siffffd"):
            return "osceleton", f"/joint ,{tags}"
        if tags == "isfff":
            return "nuitrack", "/joint ,isfff"
        return None
    if bare.lower() == "ni_mate_sync":
        return "nimate", "/NI_mate_sync"
    if tags in ("fff", "fffffff") and "/" not in bare and known_joint(bare):
        return "nimate", f"/<Joint_Name> ,{tags}"
    return None


def nearly_fits(address: str, tags: str) -> str:
    """Which profile a message not understood comes close to, in words a user can act on ('' if none)."""
    bare = address.lstrip("/")
    if bare == "joint":
        return (f"OSCeleton-style /joint, but type tags ,{tags}: OSCeleton sends sifff or siffffd, "
                "OSCeleton-KinectSDK siiffffd, Nuitrack isfff (Kitchen mode -k is not supported)")
    if _QUARTZ.match(bare):
        return "OSCeleton in Quartz Composer mode (-q), which is not supported: run OSCeleton without -q"
    if bare.startswith("osceleton2/"):
        return "OSCeleton-KinectSDK2 (only /osceleton2/joint is read; face messages are ignored)"
    if bare.startswith("bodies/"):
        return "KinectV2-OSC: /bodies/<id>/joints/<Name> f f f [s] or /bodies/<id>/hands/<Left|Right> s s"
    if bare in ("face", "face_animation", "orient", "hand", "user") or bare.startswith(("user/", "orient/")):
        return "an OSCeleton extra (face, orientation, hand or centre-of-mass messages are ignored)"
    if "/" not in bare and joint_key(bare) is not None and set(tags) <= {"f", "i"}:
        return f"NI mate, which sends 3 or 7 floats per joint (got ,{tags}): pick OSC format Basic"
    return ""


class OscSource(Source):
    """A UDP socket on 127.0.0.1 (by default) that assembles OSC joint messages into frames."""

    name = "osc"

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
        parser.add_argument("--port", type=int, default=None,
                            help="UDP port (default 7000 for NI mate and auto, 12345 for KinectV2-OSC, 7110 for "
                                 "the OSCeleton family and Nuitrack)")
        parser.add_argument("--osc-format", choices=FORMATS, default="auto",
                            help="sender profile (see docs/DEVICES.md); auto recognises it from the first frame")
        parser.add_argument("--joint-set", choices=("openni_15", "kinect_v2", "kinect_v1"), default=None,
                            help="joint set the names map onto (default: the sender's own; kinect_v2 for auto)")
        parser.add_argument("--osc-scale", type=float, default=None,
                            help="metres per incoming unit, replacing the profile's (1 for NI mate, 0.001 for mm)")
        parser.add_argument("--osceleton-coords", choices=("auto", "normalised", "mm"), default="auto",
                            help="OSCeleton (OpenNI): its default 0..1 output or -xr millimetres (default: by size)")
        parser.add_argument("--proj-fov", default="60,49.5", metavar="H,V",
                            help="Nuitrack: the depth camera's field of view in degrees (default 60,49.5)")
        parser.add_argument("--max-datagram", type=int, default=DEFAULT_MAX_DATAGRAM,
                            help=f"bytes; larger datagrams are dropped and counted (default {DEFAULT_MAX_DATAGRAM})")
        parser.add_argument("--max-users", type=int, default=DEFAULT_MAX_USERS,
                            help=f"users per frame; more are dropped and counted (default {DEFAULT_MAX_USERS})")
        parser.add_argument("--fps", type=float, default=30.0, help="nominal frame rate for the header (default 30)")
        parser.add_argument("--frame-gap", type=float, default=0.05,
                            help="seconds of silence that end a frame when no frame end arrives (default 0.05)")
        parser.add_argument("--swaps", dest="swaps", action="store_true", default=True,
                            help="the tracker reports left/right swapped when the back faces it (default)")
        parser.add_argument("--no-swaps", dest="swaps", action="store_false",
                            help="the tracker's left/right labels are always anatomical")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        self.format = args.osc_format
        self.profile = None if self.format == "auto" else PROFILES[self.format]
        default_port = 7000 if self.profile is None else self.profile.port
        self.port = default_port if args.port is None else int(args.port)
        if not 0 <= self.port <= 65535:
            raise ConfigError(f"--port must be 0..65535, got {self.port}")
        if args.osc_scale is not None and not (math.isfinite(args.osc_scale) and args.osc_scale > 0):
            raise ConfigError(f"--osc-scale must be a positive number, got {args.osc_scale}")
        if not (math.isfinite(args.fps) and args.fps > 0):
            raise ConfigError(f"--fps must be a positive number, got {args.fps}")
        if not (math.isfinite(args.frame_gap) and args.frame_gap > 0):
            raise ConfigError(f"--frame-gap must be a positive number of seconds, got {args.frame_gap}")
        if not 64 <= args.max_datagram <= MAX_UDP:
            raise ConfigError(f"--max-datagram must be 64..{MAX_UDP} bytes, got {args.max_datagram}")
        if not 1 <= args.max_users <= 64:
            raise ConfigError(f"--max-users must be 1..64, got {args.max_users}")
        self.fov = _parse_fov(args.proj_fov)
        self.host = args.host
        set_name = args.joint_set or (AUTO_JOINT_SET if self.profile is None else self.profile.joint_set)
        self.joint_set = joint_set(set_name)
        self.lookup = _joint_lookup(self.joint_set.name)
        self.frame_gap = float(args.frame_gap)
        self.max_datagram = int(args.max_datagram)
        self.max_users = int(args.max_users)
        self._scale_override = args.osc_scale
        self._osceleton_coords = args.osceleton_coords
        self._sock: socket.socket | None = None
        self._closed = threading.Event()
        self._users: dict[str, _UserFrame] = {}
        self._previous_users: set[str] = set()
        self._over_cap: set[str] = set()
        self._seq = 0
        self._t0 = 0.0
        self._last_joint_t = 0.0
        self.notify: Callable[..., None] | None = None
        """Set by the reader: ``notify(**fields)`` writes one ``status`` line (the profile chosen, the first
        message not understood)."""
        self.counts = {"datagrams": 0, "messages": 0, "joints": 0, "frames": 0, "rejected": 0,
                       "unknown_addresses": 0, "unknown_joints": 0, "ignored_expressions": 0, "malformed": 0,
                       "oversize": 0, "nonfinite": 0, "out_of_range": 0, "users_over_cap": 0, "users_lost": 0,
                       "other_sender": 0}
        self.unknown_examples: list[str] = []
        self.first_unknown: dict | None = None
        self.chosen_why = "" if self.profile is None else "set by --osc-format"
        self._announced = False

    # ---------------------------------------------------------------- Source

    def open(self) -> TakeHeader:
        if OscPacket is None:
            raise DeviceError("the osc source needs the python-osc package; reinstall the add-on "
                              "(its wheels carry it) or pip install python-osc")
        # python-osc logs a warning on the root logger for every type tag it does not know; a sender of
        # garbage would flood stderr with them. The datagram is still counted here.
        logging.getLogger().addFilter(_drop_unhandled_type_warnings)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER_BYTES)
        except OSError:
            pass  # the system's default buffer still works; bursts may drop sooner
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
        osc_meta = {"host": self.host, "port": self.port, "format": self.format,
                    "profile": None if self.profile is None else self.profile.key}
        return TakeHeader(joint_set=self.joint_set.name, fps=float(self.args.fps), source=f"osc:{self.format}",
                          space="kinect_camera", swaps_when_back_facing=bool(self.args.swaps),
                          meta={"osc": osc_meta})

    def frames(self) -> Iterator[Frame]:
        sock = self._sock
        while not self._closed.is_set():
            try:
                data = sock.recv(MAX_UDP)
            except socket.timeout:
                frame = self._flush()
                if frame is not None:
                    yield frame
                continue
            except OSError:
                return  # closed from another thread
            yield from self.handle_datagram(data)
            if self._users and time.monotonic() - self._last_joint_t > self.frame_gap:
                frame = self._flush()  # the sender went quiet while other datagrams kept arriving
                if frame is not None:
                    yield frame

    def stats(self) -> dict:
        return {**self.counts, "port": self.port, "format": self.format,
                "profile": None if self.profile is None else self.profile.key,
                "profile_title": None if self.profile is None else self.profile.title,
                "profile_why": self.chosen_why, "unknown_examples": self.unknown_examples[:10],
                "first_unknown": self.first_unknown, "note": self.status_text()}

    def status_text(self) -> str:
        """One line for the sidebar: which sender, or why nothing is understood."""
        if self.profile is not None and self.counts["joints"]:
            text = f"OSC sender: {self.profile.title} ({self.chosen_why})"
        elif self.profile is not None:
            text = f"OSC sender: {self.profile.title}, waiting for joints"
        else:
            text = "OSC: waiting for a sender"
        if self.first_unknown is not None and (not self.counts["joints"] or self.profile is None):
            text += " — " + self.first_unknown["line"]
        return text

    def close(self) -> None:
        self._closed.set()
        if self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass

    # ---------------------------------------------------------------- datagrams

    def handle_datagram(self, data: bytes) -> list[Frame]:
        """Frames completed by one datagram; never raises for anything that arrives."""
        self.counts["datagrams"] += 1
        if len(data) > self.max_datagram:
            return self._reject("oversize")
        if data[:1] in (b"@", b"?"):
            self.counts["messages"] += 1
            return self._reject("ignored_expressions")
        try:
            packet = OscPacket(with_leading_slash(data))
            messages = [(t.message.address, list(t.message.params), _type_tag(t.message.dgram))
                        for t in packet.messages]
        except (ParseError, ValueError, IndexError, TypeError, OverflowError, UnicodeDecodeError):
            return self._reject("malformed")
        except Exception:  # python-osc on input nobody foresaw: still one malformed datagram, never a crash
            return self._reject("malformed")
        if not messages:
            return self._reject("malformed")
        frames: list[Frame] = []
        useful = False
        why = None
        ended_users: list[str] = []
        touched: list[str] = []
        for address, params, tags in messages:
            self.counts["messages"] += 1
            try:
                decoded = self._decode(address, tags, params)
            except Exception:  # a message no decoder foresaw: counted, never a crash of the reader
                decoded = Decoded(rejected="malformed")
            if decoded.rejected is not None:
                why = why or decoded.rejected
                continue
            joints = [j for j in decoded.joints if all(abs(c) <= MAX_COORDINATE_M for c in j.position)]
            if decoded.joints and not joints:  # a body is never 100 m away: a broken sender
                why = why or "out_of_range"
                continue
            useful = True
            for joint in joints:
                frames.extend(self._store(joint))
                if joint.user not in touched:
                    touched.append(joint.user)
            if decoded.user_end is not None:
                ended_users.append(decoded.user_end)
            if decoded.lost_user is not None:
                self.counts["users_lost"] += 1
                frames.extend(self._end_user(decoded.lost_user, lost=True))
            if decoded.frame_end:
                frame = self._flush()
                if frame is not None:
                    frames.append(frame)
        if data[:8] == b"#bundle\0" and self.profile is not None and self.profile.key in BUNDLED:
            ended_users.extend(u for u in touched if u not in ended_users)
        for user in ended_users:
            frames.extend(self._end_user(user))
        if not useful:
            return self._reject(why or "malformed")
        if not self._announced and self.counts["joints"]:
            self._announced = True
            self._notify(osc_profile=self.profile.key, source_status=self.status_text())
        return frames

    def _reject(self, counter: str) -> list[Frame]:
        self.counts[counter] += 1
        self.counts["rejected"] += 1
        return []

    # ---------------------------------------------------------------- messages

    def _decode(self, address: str, tags: str, params: list) -> Decoded:
        bare = address.lstrip("/")
        if bare.startswith(("@", "?")) or address.startswith(("@", "?")):
            return Decoded(rejected="ignored_expressions")
        lowered = bare.lower()
        if lowered in ("new_user", "new_skel", "exit_user", "re-enter_user", "calib_start", "calib_fail"):
            return Decoded() if params and isinstance(params[0], int) else Decoded(rejected="malformed")
        if lowered == "lost_user":
            if not (params and isinstance(params[0], int) and not isinstance(params[0], bool)):
                return Decoded(rejected="malformed")
            return Decoded(lost_user=str(params[0]))
        if self.profile is None:
            found = recognise(address, tags, lambda name: self._index(name) is not None)
            if found is None:
                return self._unknown(address, tags)
            self._choose(*found)
        decoded = self._decode_with(self.profile.key, bare, tags, params)
        if decoded.rejected == "unknown_addresses":
            other = recognise(address, tags, lambda name: True)
            if other is not None and other[0] != self.profile.key:
                self.counts["other_sender"] += 1
            return self._unknown(address, tags)
        return decoded

    def _choose(self, key: str, why: str) -> None:
        self.profile = PROFILES[key]
        self.chosen_why = f"recognised from {why}"
        self._announced = True
        note = ""
        if key == "osceleton":
            note = ("OSCeleton's default 0..1 output and its -xr millimetres have the same type tags; "
                    "told apart by size (--osceleton-coords sets it)")
        self._notify(osc_profile=key, source_status=f"OSC sender: {self.profile.title} ({self.chosen_why})"
                     + (f"; {note}" if note else ""))

    def _notify(self, **fields) -> None:
        if self.notify is not None:
            try:
                self.notify(**fields)
            except Exception:  # a status line that cannot be written must not stop the frames
                pass

    def _unknown(self, address: str, tags: str) -> Decoded:
        if len(self.unknown_examples) < 10 and address[:80] not in self.unknown_examples:
            self.unknown_examples.append(address[:80])
        if self.first_unknown is None:
            hint = nearly_fits(address, tags)
            line = f"first message not understood: {address[:80]} ,{tags[:20]}"
            line += f"; nearly fits {hint}" if hint else "; no sender profile fits it"
            self.first_unknown = {"address": address[:80], "type_tags": tags[:20], "nearly_fits": hint, "line": line}
            self._notify(source_status=line)
        return Decoded(rejected="unknown_addresses")

    def _decode_with(self, key: str, bare: str, tags: str, params: list) -> Decoded:
        if key == "nimate":
            return self._nimate(bare, params)
        if key == "kinectv2osc":
            return self._kinectv2osc(bare, tags, params)
        if bare != ("osceleton2/joint" if key == "osceleton_kinectsdk2" else "joint"):
            return Decoded(rejected="unknown_addresses")
        if key in ("osceleton_kinectsdk", "osceleton_kinectsdk2"):
            return self._kinectsdk(tags, params)
        if key == "osceleton":
            return self._osceleton(tags, params)
        return self._nuitrack(tags, params)

    def _nimate(self, bare: str, params: list) -> Decoded:
        if bare.lower() == "ni_mate_sync":
            return Decoded(frame_end=True)
        if len(params) not in (3, 7) or not all(_is_number(v) for v in params):
            return Decoded(rejected="unknown_addresses")
        user = "0"
        name_words = []
        for w in (w for w in re.split(r"[_/]+", bare[:120]) if w):
            if w.isdigit():
                user = _user_id(w)
                if user is None:
                    return Decoded(rejected="malformed")
            elif w.lower() != "skeleton":
                name_words.append(w)
        values = [float(v) for v in params]
        if not all(math.isfinite(v) for v in values):
            return Decoded(rejected="nonfinite")
        s = self._unit(1.0)
        x, y, z = values[:3]
        orientation = None
        if len(values) == 7:
            w, qx, qy, qz = values[3:]
            # Delicode's Blender add-on reads (w, x, y, z) and applies Quaternion((−w, x, −z, y)) in Blender's
            # frame; brought back through our camera → world turn that is (w, x, −y, z) in camera space.
            orientation = (w, qx, -qy, qz)
        return Decoded(joints=[Joint(user, "_".join(name_words), (-x * s, y * s, -z * s), TRACKED, orientation)])

    def _kinectv2osc(self, bare: str, tags: str, params: list) -> Decoded:
        m = _BODIES.match(bare)
        if m is None:
            return Decoded(rejected="unknown_addresses")
        body, kind, name = m.group(1), m.group(2), m.group(3)
        user = _user_id(body)
        if kind == "hands":
            if tags != "ss" or name not in ("Left", "Right"):
                return Decoded(rejected="unknown_addresses")
            return Decoded(user_end=user if name == "Right" else None)
        if tags not in ("fffs", "fff"):
            return Decoded(rejected="unknown_addresses")
        values = [float(v) for v in params[:3]]
        if not all(math.isfinite(v) for v in values):
            return Decoded(rejected="nonfinite")
        state = TRACKED
        if tags == "fffs":
            state = STATE_WORDS.get(params[3].lower()[:20])
            if state is None:
                return Decoded(rejected="malformed")
        s = self._unit(1.0)
        return Decoded(joints=[Joint(user, name, tuple(v * s for v in values), state)])

    def _kinectsdk(self, tags: str, params: list) -> Decoded:
        if tags != "siiffffd":
            return Decoded(rejected="unknown_addresses")
        name, sensor, user = params[0][:40], params[1], params[2]
        if abs(sensor) > 99 or abs(user) > 10**9:
            return Decoded(rejected="malformed")
        values = [float(v) for v in params[3:7]]
        if not all(math.isfinite(v) for v in values):
            return Decoded(rejected="nonfinite")
        x, y, z, confidence = values
        s = self._unit(0.001)
        who = str(user) if sensor == 0 else f"{sensor}.{user}"
        joint = Joint(who, name, (x * s, -y * s, z * s), confidence_state(confidence))
        return Decoded(joints=[joint], user_end=who if name == "r_foot" else None)

    def _osceleton(self, tags: str, params: list) -> Decoded:
        if tags not in ("sifff", "siffffd"):
            return Decoded(rejected="unknown_addresses")
        name, user = params[0][:40], params[1]
        if abs(user) > 10**9:
            return Decoded(rejected="malformed")
        values = [float(v) for v in params[2:5]]
        if not all(math.isfinite(v) for v in values):
            return Decoded(rejected="nonfinite")
        state = TRACKED
        if len(params) > 5:
            confidence = float(params[5])
            state = confidence_state(confidence)
        coords = "mm" if len(params) > 5 else self._osceleton_coords  # -xb/-xg (with confidence) are raw mm
        if coords == "auto":
            if values[2] == 0.0:
                return Decoded(rejected="out_of_range")  # a joint at the lens: no size to tell the form by
            coords = "normalised" if abs(values[2]) < OSCELETON_NORMALISED_Z_MAX else "mm"
            self._osceleton_coords = coords
        if coords == "normalised":
            values = list(osceleton_denormalise(*values))
        s = self._unit(0.001)
        return Decoded(joints=[Joint(str(user), name, tuple(v * s for v in values), state)])

    def _nuitrack(self, tags: str, params: list) -> Decoded:
        if tags != "isfff":
            return Decoded(rejected="unknown_addresses")
        user, name = params[0], params[1][:40]
        if abs(user) > 10**9:
            return Decoded(rejected="malformed")
        values = [float(v) for v in params[2:5]]
        if not all(math.isfinite(v) for v in values):
            return Decoded(rejected="nonfinite")
        if values[2] <= 0:
            return Decoded(rejected="out_of_range")
        position = projective_to_camera(*values, self.fov)
        if self._scale_override is not None:
            position = tuple(c * self._scale_override * 1000.0 for c in position)
        return Decoded(joints=[Joint(str(user), name, position, TRACKED)])

    def _unit(self, native: float) -> float:
        return self._scale_override if self._scale_override is not None else native

    # ---------------------------------------------------------------- frames

    def _index(self, name: str) -> int | None:
        key = joint_key(name)
        if key is None:
            return None
        aliases = self.profile.aliases.get(self.joint_set.name, {}) if self.profile is not None else {}
        if key[1] == "" and key[0] in aliases:
            key = (aliases[key[0]], "")
        return self.lookup.get(key)

    def _store(self, joint: Joint) -> list[Frame]:
        index = self._index(joint.name)
        if index is None:
            self.counts["unknown_joints"] += 1
            return []
        done = []
        pending = self._users.get(joint.user)
        if pending is not None and (index in pending.seen or pending.ended):
            frame = self._flush()  # this user's joint repeats: the previous frame is complete
            if frame is not None:
                done.append(frame)
            pending = None
        if pending is None:
            if len(self._users) >= self.max_users:
                if joint.user not in self._over_cap:  # counted once per user and frame
                    self._over_cap.add(joint.user)
                    self.counts["users_over_cap"] += 1
                return done
            n = len(self.joint_set)
            pending = _UserFrame(positions=np.full((n, 3), np.nan), states=np.zeros(n, dtype=np.int8))
            self._users[joint.user] = pending
        pending.positions[index] = joint.position
        pending.states[index] = joint.state
        if joint.orientation is not None and all(math.isfinite(c) for c in joint.orientation):
            if pending.orientations is None:
                pending.orientations = np.full((len(self.joint_set), 4), np.nan)
            pending.orientations[index] = joint.orientation
        pending.seen.add(index)
        self.counts["joints"] += 1
        self._last_joint_t = time.monotonic()
        return done

    def _end_user(self, user: str, lost: bool = False) -> list[Frame]:
        """A user's joints for this frame are all here; the frame goes once every expected user has ended."""
        pending = self._users.get(user)
        if lost:
            self._previous_users.discard(user)
            if pending is None:
                return []
        if pending is None:
            return []
        pending.ended = True
        if all(f.ended for f in self._users.values()) and self._previous_users <= set(self._users):
            frame = self._flush()
            return [] if frame is None else [frame]
        return []

    def _flush(self) -> Frame | None:
        """The frame of every user with at least one joint since the last one; None if there is none."""
        users = {u: f for u, f in self._users.items() if f.seen}
        self._users = {}
        self._over_cap = set()
        if not users:
            return None
        self._previous_users = set(users)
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


def _drop_unhandled_type_warnings(record: logging.LogRecord) -> bool:
    return not str(record.msg).startswith("Unhandled parameter type")


def _parse_fov(text: str) -> tuple[float, float]:
    try:
        h, v = (float(p) for p in str(text).split(","))
    except ValueError:
        raise ConfigError(f"--proj-fov must be two angles in degrees like 60,49.5, got {text!r}") from None
    if not (1.0 <= h <= 179.0 and 1.0 <= v <= 179.0):
        raise ConfigError(f"--proj-fov angles must be 1..179 degrees, got {text!r}")
    return h, v


def _user_order(user: str):
    return (0, int(user)) if user.isdigit() else (1, user)


SOURCE = OscSource
