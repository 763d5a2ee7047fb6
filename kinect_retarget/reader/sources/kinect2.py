"""Kinect v2 body frames through our own ctypes binding of the Kinect for Windows SDK 2.0 (Kinect20.dll).

Call order (as in the SDK's BodyBasics sample): ``GetDefaultKinectSensor`` →
``IKinectSensor::Open`` → ``get_BodyFrameSource`` → ``IBodyFrameSource::OpenReader``
(the source is released at once), then per frame ``IBodyFrameReader::AcquireLatestFrame``
(``E_PENDING`` = no new frame yet) → ``IBodyFrame::get_RelativeTime``,
``get_FloorClipPlane``, ``GetAndRefreshBodyData(6, bodies)`` → per tracked
``IBody``: ``get_TrackingId``, ``GetJoints(25)``, ``GetJointOrientations(25)``,
``get_HandLeftState``, ``get_HandRightState``, ``get_ClippedEdges``. The six
IBody pointers are ours: created by the first refresh, refreshed in place after,
released on close together with the reader and the (closed) sensor.

Every vtable slot, struct size and field offset below is taken from the SDK's
``Kinect.h`` (MIDL-generated, SDK 2.0, "C style interface" section): slots
count from 0 with IUnknown's QueryInterface/AddRef/Release; see docs/DEVICES.md.

Output: joint set ``kinect_v2`` in Kinect camera space (metres, +Y up, docs/DESIGN.md#coordinates);
not-tracked joints become NaN; orientations converted from the SDK's x, y, z, w
to w, x, y, z; the header carries the first frame's floor clip plane.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import threading
import time
from typing import Iterator

import numpy as np

from ...core.skeleton import NOT_TRACKED, Body, Frame, TakeHeader
from ...errors import ConfigError, DeviceError
from . import _native
from ._native import HRESULT, ULONG, ComObject
from ._options import add_first_frame_timeout, add_lib_option
from .base import Source

BODY_COUNT = 6  # Kinect.h: #define BODY_COUNT 6
JOINT_COUNT = 25  # Kinect.h: JointType_Count = JointType_ThumbRight + 1
TICKS_PER_SECOND = 10_000_000  # TIMESPAN is INT64 in 100 ns units
LIB_ENV = "KINECT_RETARGET_KINECT20_LIB"


# Kinect.h structs: enums are 4-byte ints, floats are 4 bytes, no packing pragma.
class CameraSpacePoint(ctypes.Structure):
    _fields_ = [("X", ctypes.c_float), ("Y", ctypes.c_float), ("Z", ctypes.c_float)]


class Joint(ctypes.Structure):
    _fields_ = [("JointType", ctypes.c_int32), ("Position", CameraSpacePoint), ("TrackingState", ctypes.c_int32)]


class Vector4(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float), ("w", ctypes.c_float)]


class JointOrientation(ctypes.Structure):
    _fields_ = [("JointType", ctypes.c_int32), ("Orientation", Vector4)]


# Same layouts as numpy record types, to turn a whole array into positions at once.
JOINT_DTYPE = np.dtype([("type", "<i4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("state", "<i4")])
ORIENTATION_DTYPE = np.dtype([("type", "<i4"), ("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("w", "<f4")])
assert JOINT_DTYPE.itemsize == ctypes.sizeof(Joint) == 20
assert ORIENTATION_DTYPE.itemsize == ctypes.sizeof(JointOrientation) == 20

_P = ctypes.POINTER
_VP = ctypes.c_void_p
_RELEASE = (2, ULONG, ())

# Vtable slots from Kinect.h (C style interface): (slot, restype, argtypes after This).
VTABLE: dict[str, dict[str, tuple[int, object, tuple]]] = {
    "IKinectSensor": {
        "Release": _RELEASE,
        "Open": (6, HRESULT, ()),
        "Close": (7, HRESULT, ()),
        "get_IsAvailable": (9, HRESULT, (_P(ctypes.c_ubyte),)),
        "get_BodyFrameSource": (12, HRESULT, (_P(_VP),)),
    },
    "IBodyFrameSource": {
        "Release": _RELEASE,
        "OpenReader": (8, HRESULT, (_P(_VP),)),
    },
    "IBodyFrameReader": {
        "Release": _RELEASE,
        "AcquireLatestFrame": (6, HRESULT, (_P(_VP),)),
    },
    "IBodyFrame": {
        "Release": _RELEASE,
        "GetAndRefreshBodyData": (3, HRESULT, (ctypes.c_uint32, _P(_VP))),
        "get_FloorClipPlane": (4, HRESULT, (_P(Vector4),)),
        "get_RelativeTime": (5, HRESULT, (_P(ctypes.c_int64),)),
    },
    "IBody": {
        "Release": _RELEASE,
        "GetJoints": (3, HRESULT, (ctypes.c_uint32, _P(Joint))),
        "GetJointOrientations": (4, HRESULT, (ctypes.c_uint32, _P(JointOrientation))),
        "get_HandLeftState": (9, HRESULT, (_P(ctypes.c_int32),)),
        "get_HandRightState": (11, HRESULT, (_P(ctypes.c_int32),)),
        "get_ClippedEdges": (13, HRESULT, (_P(ctypes.c_uint32),)),
        "get_TrackingId": (14, HRESULT, (_P(ctypes.c_uint64),)),
        "get_IsTracked": (15, HRESULT, (_P(ctypes.c_ubyte),)),
    },
}

_SENSOR_HINT = ("Check that the Kinect v2 is on a USB 3.0 port with its power supply plugged in, that no other "
                "program uses it, and that the SDK 2.0's 'Kinect Configuration Verifier' passes")
_INSTALL_HINT = ("Install the Kinect for Windows SDK 2.0 (it puts Kinect20.dll in System32); it runs on "
                 "Windows 8/10/11 only — on other systems Kinect v2 body tracking is not available")


def body_from_arrays(tracking_id: int, joints: ctypes.Array, orientations: ctypes.Array,
                     hands: tuple[int, int], clipped: int) -> Body:
    """A ``Body`` from the SDK's ``Joint[25]`` and ``JointOrientation[25]`` arrays.

    Positions ``(25, 3)`` metres, camera space; states ``(25,)`` as the SDK's
    TrackingState (0/1/2); not-tracked joints get NaN positions (the SDK reports
    stale or zero values there); orientations ``(25, 4)`` w, x, y, z (zeros for
    the leaf joints, as the SDK reports them).
    """
    j = np.frombuffer(joints, dtype=JOINT_DTYPE, count=JOINT_COUNT)
    o = np.frombuffer(orientations, dtype=ORIENTATION_DTYPE, count=JOINT_COUNT)
    states = np.clip(j["state"], 0, 2).astype(np.int8)
    # float32 from the SDK; rounded to a micrometre so the JSON carries no float32 noise digits
    positions = np.round(np.stack([j["x"], j["y"], j["z"]], axis=-1).astype(np.float64), 6)
    positions[states == NOT_TRACKED] = np.nan
    quats = np.round(np.stack([o["w"], o["x"], o["y"], o["z"]], axis=-1).astype(np.float64), 7)
    return Body(id=str(tracking_id), positions=positions, states=states, orientations=quats,
                hands=(int(hands[0]), int(hands[1])), clipped=int(clipped))


class Kinect2Source(Source):
    """Live Kinect v2 bodies (up to six) through the Kinect for Windows SDK 2.0."""

    name = "kinect2"

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_lib_option(parser)
        add_first_frame_timeout(parser)
        parser.add_argument("--poll-ms", type=float, default=4.0, metavar="MS",
                            help="kinect2: wait between polls while no new frame is ready")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        self.first_frame_timeout = float(getattr(args, "first_frame_timeout", 5.0))
        self.poll_s = float(getattr(args, "poll_ms", 4.0)) / 1000.0
        if not self.first_frame_timeout > 0 or not self.poll_s > 0:
            raise ConfigError("--first-frame-timeout and --poll-ms must be positive")
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._sensor: ComObject | None = None
        self._reader: ComObject | None = None
        self._bodies = (ctypes.c_void_p * BODY_COUNT)()
        self._body_objects: list[ComObject | None] = [None] * BODY_COUNT
        self._pending: Frame | None = None
        self._t0: int | None = None
        self._seq = 0
        self._empty_polls = 0
        self._floor: tuple[float, float, float, float] | None = None
        self.library_name = ""

    # ------------------------------------------------------------ lifecycle

    def open(self) -> TakeHeader:
        if not _native.IS_WINDOWS and not (getattr(self.args, "lib", None) or os.environ.get(LIB_ENV)):
            raise DeviceError("Kinect v2 body tracking needs the Kinect for Windows SDK 2.0, which runs on Windows "
                              "only; use a recorded take (--source replay) or a networked reader (--source tcp) on "
                              "this machine")
        lib, self.library_name = _native.load_library(
            getattr(self.args, "lib", None), env_var=LIB_ENV, default_names=("Kinect20.dll",),
            what="the Kinect for Windows SDK 2.0 (Kinect20.dll)", install_hint=_INSTALL_HINT, stdcall=True)
        _init_com()
        get_default = _native.bind(lib, "GetDefaultKinectSensor", HRESULT, [ctypes.POINTER(ctypes.c_void_p)],
                                   what=self.library_name)
        out = ctypes.c_void_p()
        hr = get_default(ctypes.byref(out))
        if _native.failed(hr):
            raise DeviceError(f"GetDefaultKinectSensor failed with HRESULT {_native.hresult_text(hr)}. "
                              f"{_SENSOR_HINT}")
        if not out.value:
            raise DeviceError(f"GetDefaultKinectSensor found no Kinect v2 sensor. {_SENSOR_HINT}")
        try:
            self._sensor = ComObject(out.value, "IKinectSensor", VTABLE["IKinectSensor"])
            self._sensor.check("Open", hint=_SENSOR_HINT)
            src = ctypes.c_void_p()
            self._sensor.check("get_BodyFrameSource", ctypes.byref(src), hint=_SENSOR_HINT)
            source = ComObject(src.value, "IBodyFrameSource", VTABLE["IBodyFrameSource"])
            try:
                rd = ctypes.c_void_p()
                source.check("OpenReader", ctypes.byref(rd), hint=_SENSOR_HINT)
                self._reader = ComObject(rd.value, "IBodyFrameReader", VTABLE["IBodyFrameReader"])
            finally:
                source.release()
            self._pending = self._wait_first_frame()
        except BaseException:
            self._release_all()
            raise
        return TakeHeader(joint_set="kinect_v2", fps=30.0, source=self.name, space="kinect_camera",
                          swaps_when_back_facing=True, floor=self._floor,
                          sensor={"sdk": "Kinect for Windows SDK 2.0", "library": self.library_name})

    def _wait_first_frame(self) -> Frame:
        deadline = time.monotonic() + self.first_frame_timeout
        while time.monotonic() < deadline and not self._stop.is_set():
            frame = self._acquire()
            if frame is not None:
                return frame
            self._stop.wait(self.poll_s)
        available = ctypes.c_ubyte()
        hr = self._sensor.call("get_IsAvailable", ctypes.byref(available)) if self._sensor is not None else -1
        state = ("the SDK reports it as not available (unplugged, unpowered or not on USB 3.0)"
                 if not _native.failed(hr) and not available.value else "the SDK reports it as available")
        raise DeviceError(f"the Kinect v2 opened but sent no body frame within {self.first_frame_timeout:g} s; "
                          f"{state}. {_SENSOR_HINT}")

    def frames(self) -> Iterator[Frame]:
        _init_com()  # the reader runs frames() on its own thread
        try:
            if self._pending is not None:
                frame, self._pending = self._pending, None
                yield frame
            while not self._stop.is_set():
                with self._lock:
                    if self._reader is None:
                        return
                    frame = self._acquire()
                if frame is None:
                    self._stop.wait(self.poll_s)
                else:
                    yield frame
        finally:
            self._release_all()

    def close(self) -> None:
        self._stop.set()
        self._release_all()

    def command(self, name: str, args: dict) -> dict:
        if name == "recalibrate_floor":
            if self._floor is None:
                raise DeviceError("the Kinect v2 has not reported a floor plane yet: make sure the floor is in view")
            return {"floor": list(self._floor)}
        return super().command(name, args)

    def stats(self) -> dict:
        """Counters for the reader's ``stats`` command."""
        return {"frames": self._seq, "polls_without_frame": self._empty_polls}

    def _release_all(self) -> None:
        with self._lock:
            for i, body in enumerate(self._body_objects):
                if body is not None:
                    body.release()
                self._body_objects[i] = None
                self._bodies[i] = None
            if self._reader is not None:
                self._reader.release()
                self._reader = None
            if self._sensor is not None:
                try:
                    self._sensor.call("Close")
                finally:
                    self._sensor.release()
                    self._sensor = None

    # ------------------------------------------------------------ frames

    def _acquire(self) -> Frame | None:
        """One ``AcquireLatestFrame``: the frame, or None while none is ready (E_PENDING)."""
        assert self._reader is not None
        fp = ctypes.c_void_p()
        hr = self._reader.call("AcquireLatestFrame", ctypes.byref(fp))
        if hr == _native.E_PENDING or (not _native.failed(hr) and not fp.value):
            self._empty_polls += 1
            return None
        if _native.failed(hr):
            raise DeviceError(f"IBodyFrameReader::AcquireLatestFrame failed with HRESULT "
                              f"{_native.hresult_text(hr)}: the sensor stopped delivering. {_SENSOR_HINT}")
        frame = ComObject(fp.value, "IBodyFrame", VTABLE["IBodyFrame"])
        try:
            return self._read_frame(frame)
        finally:
            frame.release()

    def _read_frame(self, frame: ComObject) -> Frame:
        ticks = ctypes.c_int64()
        frame.check("get_RelativeTime", ctypes.byref(ticks))
        plane = Vector4()
        frame.check("get_FloorClipPlane", ctypes.byref(plane))
        try:
            frame.check("GetAndRefreshBodyData", BODY_COUNT, self._bodies)
        finally:
            self._adopt_bodies()  # new IBody pointers are ours to release, even when the call failed half-way
        floor = tuple(round(float(v), 6) for v in (plane.x, plane.y, plane.z, plane.w))
        meta = None
        if any(floor) and floor != self._floor:
            meta = {"floor": list(floor)}
            self._floor = floor
        bodies = [b for b in (self._read_body(i) for i in range(BODY_COUNT)) if b is not None]
        if self._t0 is None:
            self._t0 = ticks.value
        t = (ticks.value - self._t0) / TICKS_PER_SECOND
        out = Frame(t=t, seq=self._seq, bodies=bodies, meta=meta)
        self._seq += 1
        return out

    def _adopt_bodies(self) -> None:
        for slot in range(BODY_COUNT):
            pointer = self._bodies[slot]
            body = self._body_objects[slot]
            if pointer and (body is None or body.pointer.value != pointer):
                self._body_objects[slot] = ComObject(pointer, "IBody", VTABLE["IBody"])

    def _read_body(self, slot: int) -> Body | None:
        body = self._body_objects[slot]
        if body is None:
            return None
        tracked = ctypes.c_ubyte()
        body.check("get_IsTracked", ctypes.byref(tracked))
        if not tracked.value:
            return None
        tracking_id = ctypes.c_uint64()
        body.check("get_TrackingId", ctypes.byref(tracking_id))
        joints = (Joint * JOINT_COUNT)()
        body.check("GetJoints", JOINT_COUNT, joints)
        orientations = (JointOrientation * JOINT_COUNT)()
        body.check("GetJointOrientations", JOINT_COUNT, orientations)
        left, right, clipped = ctypes.c_int32(), ctypes.c_int32(), ctypes.c_uint32()
        body.check("get_HandLeftState", ctypes.byref(left))
        body.check("get_HandRightState", ctypes.byref(right))
        body.check("get_ClippedEdges", ctypes.byref(clipped))
        return body_from_arrays(tracking_id.value, joints, orientations, (left.value, right.value), clipped.value)


def _init_com() -> None:
    """On Windows, make sure COM is initialised on this thread (harmless when it already is)."""
    if not _native.IS_WINDOWS:
        return
    try:
        ole32 = ctypes.WinDLL("ole32")
    except OSError:
        return
    ole32.CoInitializeEx.restype = HRESULT
    ole32.CoInitializeEx.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
    ole32.CoInitializeEx(None, 0)  # COINIT_MULTITHREADED; S_FALSE / RPC_E_CHANGED_MODE are fine


SOURCE = Kinect2Source
