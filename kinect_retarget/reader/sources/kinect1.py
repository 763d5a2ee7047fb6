"""Kinect for Xbox 360 (v1): motor tilt, LED and accelerometer over USB (pyusb); skeletons from the Kinect SDK 1.8.

USB control requests to the motor device (vendor 0x045E, product 0x02B0). The
request codes and the state layout are those the OpenKinect project found and
documents in libfreenect (``src/tilt.c``); the code here is our own:

* tilt: bmRequestType 0x40, bRequest 0x31, wValue = degrees × 2 as a signed
  16-bit value, clamped to ±31°;
* LED: 0x40 / 0x06, wValue = LED option (off 0, green 1, red 2, yellow 3,
  blink green 4, blink red-yellow 6);
* state: 0xC0 / 0x32, 10 bytes: accelerometer x, y, z as big-endian int16 at
  bytes 2..7 (819 counts per g), tilt angle at byte 8 (int8, half-degrees;
  −128 = unknown), tilt status at byte 9 (0 stopped, 1 at limit, 4 moving).

Kinect for Xbox 360 model 1473 and Kinect for Windows have no motor device: libfreenect
(``src/tilt.c``: ``freenect_set_tilt_degs_alt``, ``fnusb_set_led_alt``, ``update_tilt_state_alt``,
``get_reply``) reaches their motor, LED and accelerometer with bulk transfers to the audio device
(045e:02ad, or 02be/02c3 on Kinect for Windows) once its firmware runs (two USB interfaces). A command is
five little-endian uint32 (magic 0x06022009, tag, arg1, cmd, arg2) written to endpoint 0x01; the device
answers on 0x81 with 12 bytes (magic 0x0A6FE000, tag, status 0 = done):

* tilt: cmd 0x803B, arg2 = whole degrees (±31);
* LED: cmd 0x10, arg2 = off 1, blink green 2, green 3, red 4 (no yellow or red-yellow blink);
* state: 16 bytes (cmd 0x8032, arg1 0x68), answered first by 104 bytes holding accelerometer x, y, z and
  the tilt in degrees as int32 at bytes 16..31, then by the 12-byte reply.

The model comes from the camera (libfreenect ``usb_libusb10.c``): 045e:02bf is Kinect for Windows, and an
02ae camera whose bcdDevice is not 0x010B is a model 1473. Without the audio firmware (libfreenect
uploads Microsoft's ``audios.bin``; we do not ship it) the source says so, naming the model.

Skeletons (20 joints, joint set ``kinect_v1``) come from Kinect10.dll
(``NuiInitialize`` / ``NuiSkeletonTrackingEnable`` / ``NuiSkeletonGetNextFrame`` /
``NuiShutdown``), which exists on Windows only. Without it the source refuses to
start unless ``--motor-only`` is given; the motor, LED and state commands then work
and no frames are sent.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import struct
import threading
from dataclasses import dataclass
from typing import Iterator

import numpy as np

from ...core.skeleton import NOT_TRACKED, Body, Frame, TakeHeader
from ...errors import ConfigError, DeviceError
from .. import devices
from . import _native
from ._native import HRESULT
from ._options import add_first_frame_timeout, add_lib_option
from .base import Source

MICROSOFT_VENDOR = 0x045E
MOTOR_PRODUCT = 0x02B0
# libfreenect usb_libusb10.h product ids
CAMERA_PRODUCTS = {0x02AE: "Kinect for Xbox 360", 0x02BF: "Kinect for Windows"}
AUDIO_PRODUCTS = (0x02AD, 0x02BE, 0x02C3, 0x02BB)
K4W_BETA_AUDIO = 0x02BB  # "beta SDK firmware ... doesn't support motor control" (usb_libusb10.h)
MODEL_1414_BCD = 267  # an 02ae camera with this bcdDevice is the first model (separate motor device)
LIB_ENV = "KINECT_RETARGET_KINECT10_LIB"

# libfreenect (OpenKinect) tilt.c constants, credited above.
TILT_REQUEST_TYPE, TILT_REQUEST = 0x40, 0x31
LED_REQUEST_TYPE, LED_REQUEST = 0x40, 0x06
STATE_REQUEST_TYPE, STATE_REQUEST, STATE_LENGTH = 0xC0, 0x32, 10
MAX_TILT_DEGREES = 31.0
COUNTS_PER_G = 819.0  # libfreenect FREENECT_COUNTS_PER_G
GRAVITY = 9.80665
LED_OPTIONS = {"off": 0, "green": 1, "red": 2, "yellow": 3, "blink_green": 4, "blink_red_yellow": 6}
TILT_STATUS = {0x00: "stopped", 0x01: "limit", 0x04: "moving"}
USB_TIMEOUT_MS = 1000

# libfreenect tilt.c, the 1473 / Kinect for Windows commands through the audio device.
ALT_MAGIC, ALT_REPLY_MAGIC = 0x06022009, 0x0A6FE000
ALT_OUT, ALT_IN = 0x01, 0x81
ALT_TILT, ALT_LED, ALT_STATE, ALT_STATE_ARG = 0x803B, 0x10, 0x8032, 0x68
ALT_LED_OPTIONS = {"off": 1, "blink_green": 2, "green": 3, "red": 4}
ALT_STATE_LENGTH = 104


@dataclass(frozen=True)
class MotorState:
    """The motor's state report: accelerometer ``(3,)`` raw counts and m/s² (sensor axes), tilt in degrees."""

    accelerometer_raw: tuple[int, int, int]
    accelerometer_ms2: tuple[float, float, float]
    tilt_degrees: float | None  # None when the motor reports "unknown" (-128)
    tilt_status: str

    def as_dict(self) -> dict:
        return {"accelerometer_raw": list(self.accelerometer_raw),
                "accelerometer_ms2": [round(v, 4) for v in self.accelerometer_ms2],
                "tilt_degrees": self.tilt_degrees, "tilt_status": self.tilt_status}


def tilt_request(degrees: float) -> tuple[int, int, int, int]:
    """``(bmRequestType, bRequest, wValue, wIndex)`` for a tilt to ``degrees`` (clamped to ±31°)."""
    d = float(degrees)
    if not np.isfinite(d):
        raise ConfigError(f"tilt {degrees!r}: give a number of degrees between -31 and 31")
    d = min(MAX_TILT_DEGREES, max(-MAX_TILT_DEGREES, d))
    return TILT_REQUEST_TYPE, TILT_REQUEST, int(round(d * 2)) & 0xFFFF, 0


def led_request(option: str | int) -> tuple[int, int, int, int]:
    """``(bmRequestType, bRequest, wValue, wIndex)`` for an LED option (a name of ``LED_OPTIONS`` or its number)."""
    if isinstance(option, str):
        key = option.strip().lower().replace("-", "_").replace(" ", "_")
        if key not in LED_OPTIONS:
            raise ConfigError(f"LED option {option!r}: use one of {', '.join(LED_OPTIONS)}")
        value = LED_OPTIONS[key]
    else:
        value = int(option)
        if value not in LED_OPTIONS.values():
            raise ConfigError(f"LED option {option!r}: use one of {sorted(LED_OPTIONS.values())} or a name")
    return LED_REQUEST_TYPE, LED_REQUEST, value, 0


def parse_state(data) -> MotorState:
    """Decode the motor's 10-byte state report (layout in the module docstring)."""
    raw = bytes(data)
    if len(raw) != STATE_LENGTH:
        raise DeviceError(f"Kinect v1 motor state: expected {STATE_LENGTH} bytes, got {len(raw)}; "
                          "is this a Kinect for Xbox 360 motor (045e:02b0)?")
    ax, ay, az = struct.unpack(">hhh", raw[2:8])
    (tilt,) = struct.unpack("b", raw[8:9])
    ms2 = tuple(v / COUNTS_PER_G * GRAVITY for v in (ax, ay, az))
    return MotorState((ax, ay, az), ms2, None if tilt == -128 else tilt / 2.0,
                      TILT_STATUS.get(raw[9], f"unknown (0x{raw[9]:02x})"))


class Kinect1Motor:
    """The motor/LED/accelerometer part of a Kinect for Xbox 360, over any pyusb-like device."""

    def __init__(self, device):
        self.device = device

    @classmethod
    def find(cls, index: int = 0) -> "Kinect1Motor | Kinect1AudioMotor":
        """The ``index``-th Kinect v1 motor: the motor device 045e:02b0 of a model 1414, else the audio device
        of a model 1473 or Kinect for Windows; ``DeviceError`` naming the model and what to do otherwise."""
        backend, _, problem = devices._usb_backend()
        if backend is None:
            raise DeviceError(f"cannot reach the Kinect v1 motor: {problem}")
        import usb.core

        def find_all(product):
            return list(usb.core.find(find_all=True, idVendor=MICROSOFT_VENDOR, idProduct=product, backend=backend))

        try:
            return find_motor(find_all, index)
        except DeviceError:
            raise
        except Exception as e:  # libusb enumeration errors
            raise DeviceError(f"the USB scan for a Kinect v1 motor failed: {e}") from None

    def _transfer(self, what: str, *args):
        try:
            return self.device.ctrl_transfer(*args, USB_TIMEOUT_MS)
        except NotImplementedError:
            raise DeviceError(f"Kinect v1 {what}: pyusb cannot use the motor with its current driver; on Windows "
                              "install WinUSB for 'Xbox NUI Motor' with Zadig") from None
        except Exception as e:  # usb.core.USBError: permission, unplugged, timeout
            hint = " (add the udev rule from docs/DEVICES.md and replug)" if getattr(e, "errno", None) == 13 else ""
            raise DeviceError(f"Kinect v1 {what} failed: {e}{hint}") from None

    def set_tilt(self, degrees: float) -> float:
        """Ask the motor to tilt to ``degrees`` (clamped to ±31°); returns the angle sent."""
        bm, req, value, index = tilt_request(degrees)
        self._transfer("tilt", bm, req, value, index, None)
        signed = value - 0x10000 if value & 0x8000 else value
        return signed / 2.0

    def set_led(self, option: str | int) -> int:
        bm, req, value, index = led_request(option)
        self._transfer("LED", bm, req, value, index, None)
        return value

    def state(self) -> MotorState:
        return parse_state(self._transfer("state read", STATE_REQUEST_TYPE, STATE_REQUEST, 0, 0, STATE_LENGTH))


def kinect1_model(camera) -> str:
    """"Kinect for Windows", "Kinect for Xbox 360 model 1473" or "… model 1414" for a camera device."""
    if int(camera.idProduct) == 0x02BF:
        return "Kinect for Windows"
    return "Kinect for Xbox 360 model " + ("1414" if int(getattr(camera, "bcdDevice", MODEL_1414_BCD)) ==
                                           MODEL_1414_BCD else "1473")


def _interfaces(device) -> int:
    try:
        return int(device.get_active_configuration().bNumInterfaces)
    except Exception:  # not configured, or no access: firmware state unknown
        return 0


def find_motor(find_all, index: int = 0):
    """The motor of the ``index``-th Kinect v1 among the devices ``find_all(product_id)`` lists (see ``find``)."""
    motors = find_all(MOTOR_PRODUCT)
    if len(motors) > index:
        return Kinect1Motor(motors[index])
    cameras = [c for product in CAMERA_PRODUCTS for c in find_all(product)]
    newer = [c for c in cameras if kinect1_model(c) != "Kinect for Xbox 360 model 1414"]
    audio = [a for product in AUDIO_PRODUCTS for a in find_all(product)]
    if not newer and not audio:
        raise DeviceError("no Kinect for Xbox 360 motor (USB 045e:02b0) is attached: plug the sensor's power "
                          "supply in (the motor needs it) and check `python -m kinect_retarget devices`")
    model = kinect1_model(newer[0]) if newer else ("Kinect for Windows" if any(
        int(a.idProduct) != 0x02AD for a in audio) else "Kinect for Xbox 360 model 1473")
    ready = [a for a in audio if _interfaces(a) >= 2 and int(a.idProduct) != K4W_BETA_AUDIO]
    if len(ready) > index:
        return Kinect1AudioMotor(ready[index], model)
    if any(int(a.idProduct) == K4W_BETA_AUDIO for a in audio):
        why = "its audio device runs the beta SDK firmware (045e:02bb), which has no motor control"
    elif audio:
        why = "its audio device has no firmware loaded yet (libfreenect uploads Microsoft's audios.bin; we do not ship it)"
    else:
        why = "its audio device (045e:02ad / 02be) is not attached: plug the power supply in"
    raise DeviceError(f"{model}: the motor, LED and accelerometer are reached through the audio device, but {why}; "
                      "skeletons through the Kinect SDK 1.8 still work (start without --motor-only), and the "
                      "Kinect SDK's own driver loads the firmware when the sensor is plugged into Windows")


class Kinect1AudioMotor:
    """Motor, LED and accelerometer of a Kinect model 1473 or Kinect for Windows, through its audio device."""

    def __init__(self, device, model: str = "Kinect for Xbox 360 model 1473"):
        self.device = device
        self.model = model
        self._tag = 0
        self._lock = threading.Lock()

    def _command(self, cmd: int, arg1: int = 0, arg2: int | None = None) -> bytes:
        fields = [ALT_MAGIC, self._tag, arg1, cmd] + ([] if arg2 is None else [arg2 & 0xFFFFFFFF])
        self._tag = (self._tag + 1) & 0xFFFFFFFF
        return struct.pack(f"<{len(fields)}I", *fields)

    def _io(self, what: str, fn, *args):
        try:
            return fn(*args, USB_TIMEOUT_MS)
        except NotImplementedError:
            raise DeviceError(f"{self.model} {what}: pyusb cannot use the audio device with its current driver; on "
                              "Windows install WinUSB for 'Xbox NUI Audio' with Zadig") from None
        except Exception as e:  # usb.core.USBError: permission, unplugged, timeout
            hint = " (add the udev rule from docs/DEVICES.md and replug)" if getattr(e, "errno", None) == 13 else ""
            raise DeviceError(f"{self.model} {what} failed: {e}{hint}") from None

    def _reply(self, what: str) -> None:
        data = bytes(self._io(what, self.device.read, ALT_IN, 512))
        if len(data) != 12:
            raise DeviceError(f"{self.model} {what}: the audio device answered {len(data)} bytes, expected 12")
        magic, _tag, status = struct.unpack("<3I", data)
        if magic != ALT_REPLY_MAGIC:
            raise DeviceError(f"{self.model} {what}: bad reply magic 0x{magic:08X} (expected 0x{ALT_REPLY_MAGIC:08X})")
        if status != 0:
            raise DeviceError(f"{self.model} {what}: the device refused the command (status {status})")

    def set_tilt(self, degrees: float) -> float:
        d = float(degrees)
        if not np.isfinite(d):
            raise ConfigError(f"tilt {degrees!r}: give a number of degrees between -31 and 31")
        whole = int(round(min(MAX_TILT_DEGREES, max(-MAX_TILT_DEGREES, d))))
        with self._lock:
            self._io("tilt", self.device.write, ALT_OUT, self._command(ALT_TILT, 0, whole))
            self._reply("tilt")
        return float(whole)

    def set_led(self, option: str | int) -> int:
        key = option.strip().lower().replace("-", "_").replace(" ", "_") if isinstance(option, str) else None
        if key is None:
            names = {v: k for k, v in LED_OPTIONS.items()}
            key = names.get(int(option))
        if key == "yellow":
            key = "green"  # libfreenect fnusb_set_led_alt: these models have no yellow
        if key not in ALT_LED_OPTIONS:
            raise ConfigError(f"LED option {option!r} is not available on a {self.model}: use one of "
                              f"{', '.join(ALT_LED_OPTIONS)}")
        with self._lock:
            self._io("LED", self.device.write, ALT_OUT, self._command(ALT_LED, 0, ALT_LED_OPTIONS[key]))
            self._reply("LED")
        return ALT_LED_OPTIONS[key]

    def state(self) -> MotorState:
        with self._lock:
            self._io("state read", self.device.write, ALT_OUT, self._command(ALT_STATE, ALT_STATE_ARG))
            data = bytes(self._io("state read", self.device.read, ALT_IN, 256))
            self._reply("state read")
        return parse_alt_state(data, self.model)


def parse_alt_state(data: bytes, model: str = "Kinect model 1473") -> MotorState:
    """The 104-byte state answer of the audio device: int32 accelerometer x, y, z and tilt (degrees) at 16..31."""
    if len(data) < 32:
        raise DeviceError(f"{model} state: expected {ALT_STATE_LENGTH} bytes, got {len(data)}")
    x, y, z, tilt = struct.unpack("<4i", data[16:32])
    raw = tuple(((v & 0xFFFF) ^ 0x8000) - 0x8000 for v in (x, y, z))  # libfreenect keeps the low 16 bits
    ms2 = tuple(v / COUNTS_PER_G * GRAVITY for v in raw)
    degrees = ((tilt & 0xFF) ^ 0x80) - 0x80  # (int8_t)tilt, in whole degrees on these models
    return MotorState(raw, ms2, float(degrees), "unknown (not reported by this model)")


# ------------------------------------------------------------------ Kinect SDK 1.8 skeletons

NUI_INITIALIZE_FLAG_USES_SKELETON = 0x00000008  # NuiApi.h
NUI_SKELETON_COUNT = 6
NUI_SKELETON_POSITION_COUNT = 20
NUI_SKELETON_TRACKED = 2
E_NUI_FRAME_NO_DATA = 0x83010001 - (1 << 32)  # NuiError.h, as a signed HRESULT


class NuiVector4(ctypes.Structure):
    _fields_ = [("x", ctypes.c_float), ("y", ctypes.c_float), ("z", ctypes.c_float), ("w", ctypes.c_float)]


class NuiSkeletonData(ctypes.Structure):
    """NuiSensor.h ``NUI_SKELETON_DATA`` (436 bytes with the SDK's float Vector4)."""

    _fields_ = [("eTrackingState", ctypes.c_int32), ("dwTrackingID", ctypes.c_uint32),
                ("dwEnrollmentIndex", ctypes.c_uint32), ("dwUserIndex", ctypes.c_uint32),
                ("Position", NuiVector4), ("SkeletonPositions", NuiVector4 * NUI_SKELETON_POSITION_COUNT),
                ("eSkeletonPositionTrackingState", ctypes.c_int32 * NUI_SKELETON_POSITION_COUNT),
                ("dwQualityFlags", ctypes.c_uint32)]


class NuiSkeletonFrame(ctypes.Structure):
    """NuiSensor.h ``NUI_SKELETON_FRAME`` (2664 bytes; LARGE_INTEGER aligns it to 8)."""

    _fields_ = [("liTimeStamp", ctypes.c_int64), ("dwFrameNumber", ctypes.c_uint32), ("dwFlags", ctypes.c_uint32),
                ("vFloorClipPlane", NuiVector4), ("vNormalToGravity", NuiVector4),
                ("SkeletonData", NuiSkeletonData * NUI_SKELETON_COUNT)]


assert ctypes.sizeof(NuiSkeletonData) == 436 and ctypes.sizeof(NuiSkeletonFrame) == 2664

_NO_SDK = ("skeleton tracking with the Kinect for Xbox 360 needs the Kinect for Windows SDK 1.8 (Kinect10.dll), "
           "which runs on Windows only; motor, LED and accelerometer still work: start the reader with "
           "--source kinect1 --motor-only")


def body_from_skeleton(data: NuiSkeletonData) -> Body:
    """A ``Body`` (joint set kinect_v1, skeleton space = Kinect camera space, metres) from ``NUI_SKELETON_DATA``."""
    p = np.frombuffer(data.SkeletonPositions, dtype=np.float32).reshape(NUI_SKELETON_POSITION_COUNT, 4)
    states = np.clip(np.frombuffer(data.eSkeletonPositionTrackingState, dtype=np.int32), 0, 2).astype(np.int8)
    positions = np.round(p[:, :3].astype(np.float64), 6)  # float32 metres, to a micrometre
    positions[states == NOT_TRACKED] = np.nan
    return Body(id=str(int(data.dwTrackingID)), positions=positions, states=states, clipped=int(data.dwQualityFlags))


class Kinect1Source(Source):
    """Kinect for Xbox 360: skeletons through the Kinect SDK 1.8 (Windows) and motor/LED/state commands (pyusb)."""

    name = "kinect1"

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_lib_option(parser)
        add_first_frame_timeout(parser)
        parser.add_argument("--motor-only", action="store_true",
                            help="kinect1: no skeletons, only the tilt/led/state commands (no SDK needed)")
        parser.add_argument("--motor-index", type=int, default=0, help="kinect1: which motor when several are attached")
        parser.add_argument("--no-motor", action="store_true", help="kinect1: do not look for the USB motor")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        self.motor_only = bool(getattr(args, "motor_only", False))
        self.use_motor = not bool(getattr(args, "no_motor", False))
        if self.motor_only and not self.use_motor:
            raise ConfigError("--motor-only and --no-motor leave nothing to do; drop one of them")
        self.first_frame_timeout = float(getattr(args, "first_frame_timeout", 5.0))
        self.motor: Kinect1Motor | None = None
        self.motor_problem: str | None = None
        self._nui = None
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._t0: int | None = None
        self._seq = 0
        self._floor: list[float] | None = None

    def open(self) -> TakeHeader:
        if self.use_motor:
            try:
                self.motor = Kinect1Motor.find(int(getattr(self.args, "motor_index", 0)))
            except DeviceError as e:
                if self.motor_only:
                    raise
                self.motor_problem = str(e)  # skeletons can still work; commands will say why they cannot
        if not self.motor_only:
            self._nui = self._open_nui()
        return TakeHeader(joint_set="kinect_v1", fps=30.0, source=self.name, space="kinect_camera",
                          swaps_when_back_facing=True,
                          sensor={"sdk": None if self.motor_only else "Kinect for Windows SDK 1.8",
                                  "motor": self.motor is not None})

    def _open_nui(self):
        explicit = getattr(self.args, "lib", None)
        if not _native.IS_WINDOWS and not (explicit or os.environ.get(LIB_ENV)):
            raise DeviceError(_NO_SDK)
        lib, name = _native.load_library(explicit, env_var=LIB_ENV, default_names=("Kinect10.dll",),
                                         what="the Kinect for Windows SDK 1.8 (Kinect10.dll)",
                                         install_hint=_NO_SDK, stdcall=True)
        init = _native.bind(lib, "NuiInitialize", HRESULT, [ctypes.c_uint32], what=name)
        enable = _native.bind(lib, "NuiSkeletonTrackingEnable", HRESULT, [ctypes.c_void_p, ctypes.c_uint32], what=name)
        next_frame = _native.bind(lib, "NuiSkeletonGetNextFrame", HRESULT,
                                  [ctypes.c_uint32, ctypes.POINTER(NuiSkeletonFrame)], what=name)
        shutdown = _native.bind(lib, "NuiShutdown", None, [], what=name)
        hr = init(NUI_INITIALIZE_FLAG_USES_SKELETON)
        if _native.failed(hr):
            raise DeviceError(f"NuiInitialize failed with HRESULT {_native.hresult_text(hr)}: is the Kinect plugged "
                              "in with its power supply, and the SDK 1.8 driver installed?")
        hr = enable(None, 0)
        if _native.failed(hr):
            shutdown()
            raise DeviceError(f"NuiSkeletonTrackingEnable failed with HRESULT {_native.hresult_text(hr)}")
        return next_frame, shutdown

    def frames(self) -> Iterator[Frame]:
        try:
            if self._nui is None:  # motor only: nothing to stream, stay up for commands
                self._stop.wait()
                return
            next_frame, _ = self._nui
            frame = NuiSkeletonFrame()
            waited = 0.0
            while not self._stop.is_set():
                with self._lock:
                    if self._nui is None:
                        return
                    hr = next_frame(100, ctypes.byref(frame))
                if hr == E_NUI_FRAME_NO_DATA:
                    waited += 0.1
                    if self._t0 is None and waited > self.first_frame_timeout:
                        raise DeviceError(f"the Kinect v1 sent no skeleton frame within {self.first_frame_timeout:g} "
                                          "s: is it plugged in with its power supply?")
                    continue
                if _native.failed(hr):
                    raise DeviceError(f"NuiSkeletonGetNextFrame failed with HRESULT {_native.hresult_text(hr)}")
                yield self._convert(frame)
        finally:
            self._release()

    def _convert(self, frame: NuiSkeletonFrame) -> Frame:
        bodies = [body_from_skeleton(s) for s in frame.SkeletonData if s.eTrackingState == NUI_SKELETON_TRACKED]
        ms = int(frame.liTimeStamp)  # milliseconds
        if self._t0 is None:
            self._t0 = ms
        plane = frame.vFloorClipPlane
        floor = [round(float(v), 6) for v in (plane.x, plane.y, plane.z, plane.w)]
        changed = any(floor) and floor != self._floor
        if changed:
            self._floor = floor
        out = Frame(t=(ms - self._t0) / 1000.0, seq=self._seq, bodies=bodies,
                    meta={"floor": floor} if changed else None)
        self._seq += 1
        return out

    def close(self) -> None:
        self._stop.set()
        self._release()

    def _release(self) -> None:
        with self._lock:
            if self._nui is not None:
                _, shutdown = self._nui
                self._nui = None
                shutdown()

    def stats(self) -> dict:
        """Counters for the reader's ``stats`` command."""
        return {"frames": self._seq, "motor": self.motor is not None, "skeletons": self._nui is not None}

    def command(self, name: str, args: dict) -> dict:
        if name == "recalibrate_floor":
            if self._floor is None:
                raise DeviceError("the Kinect v1 has not reported a floor plane yet (it needs skeletons from the SDK "
                                  "1.8 and the floor in view)")
            return {"floor": list(self._floor)}
        if name not in ("tilt", "led", "state"):
            return super().command(name, args)
        if self.motor is None:
            raise DeviceError(self.motor_problem or "the kinect1 source was started with --no-motor")
        if name == "tilt":
            if "degrees" not in args:
                raise ConfigError('tilt needs {"degrees": number between -31 and 31}')
            sent = self.motor.set_tilt(args["degrees"])
            return {"tilt_degrees": sent}
        if name == "led":
            option = args.get("option", args.get("led"))
            if option is None:
                raise ConfigError(f'led needs {{"option": one of {", ".join(LED_OPTIONS)}}}')
            return {"led": self.motor.set_led(option)}
        return self.motor.state().as_dict()


SOURCE = Kinect1Source
