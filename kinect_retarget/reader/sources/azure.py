"""Azure Kinect and Orbbec Femto bodies through ctypes bindings of k4a (Sensor SDK) and k4abt (Body Tracking SDK).

Call order (as in the Body Tracking SDK's simple sample): ``k4a_device_get_installed_count``
→ ``k4a_device_open`` → ``k4a_device_get_calibration`` → ``k4a_device_start_cameras``
→ ``k4abt_tracker_create``; per frame ``k4a_device_get_capture`` →
``k4abt_tracker_enqueue_capture`` → ``k4a_capture_release`` → ``k4abt_tracker_pop_result``
→ ``k4abt_frame_get_num_bodies`` / ``_get_body_id`` / ``_get_body_skeleton`` /
``_get_device_timestamp_usec`` → ``k4abt_frame_release``; on close
``k4abt_tracker_shutdown`` → ``k4abt_tracker_destroy`` → ``k4a_device_stop_cameras`` →
``k4a_device_close``. Every ``k4a_result_t`` and ``k4a_wait_result_t`` is checked;
nothing here exits the process. Waits are finite so ``close()`` is honoured within
a fraction of a second (shutdown also wakes a blocked ``pop_result``).

The Orbbec Femto Bolt / Mega use the same entry points through Orbbec's
"OrbbecSDK K4A Wrapper" (a drop-in k4a library) with Microsoft's k4abt: point
``--lib`` at the wrapper's k4a library.

Struct layouts: k4atypes.h (microsoft/Azure-Kinect-Sensor-SDK) and k4abttypes.h
(Body Tracking SDK 1.1.x, whose tracker configuration has ``model_path``).

Conversion at the source (docs/DESIGN.md#coordinates): k4abt camera space is millimetres, +X right,
+Y down, +Z forward; positions become ``(−x, −y, z) / 1000`` (Kinect camera space,
metres). That map is the rotation by 180° about Z, so each joint orientation ``q``
(w, x, y, z; joint frame → k4abt camera) becomes ``q_z180 ⊗ q = (−z, −y, x, w)``:
the same joint frame, expressed in Kinect camera axes. The joint-local axes stay
k4abt's own convention (they differ from Kinect v2's); the retargeting uses positions.
Confidence → tracking state: NONE → 0 (not tracked, position NaN), LOW (occluded,
predicted) → 1 (inferred), MEDIUM and HIGH → 2 (tracked).

Face yaw (``Body.face_yaw``, docs/DESIGN.md#torso-drive): the canonical 25-joint body drops k4abt's
face joints, so the source reads the head's turn from them first: the yaw (docs/DESIGN.md#yaw) of the
ear line ``EAR_LEFT − EAR_RIGHT`` in the sensor's own level frame (0 facing the sensor, positive
turned to the performer's left), only when NOSE and both ears are at MEDIUM confidence or above
(k4abttypes.h: MEDIUM is the highest the SDK reports; LOW is "not observed, predicted") and the ears
are at least ``FACE_MIN_EAR_SPAN`` apart horizontally; else None.
"""

from __future__ import annotations

import argparse
import ctypes
import ctypes.util
import os
import threading
import time
from typing import Iterator

import numpy as np

from ...core.coords import CAMERA_TO_BLENDER, azure_to_kinect_camera, line_yaw_deg
from ...core.skeleton import NOT_TRACKED, Body, Frame, TakeHeader
from ...errors import ConfigError, DeviceError
from . import _native
from ._options import add_first_frame_timeout, add_lib_option
from .base import Source

K4A_LIB_ENV = "KINECT_RETARGET_K4A_LIB"
K4ABT_LIB_ENV = "KINECT_RETARGET_K4ABT_LIB"
JOINT_COUNT = 32  # K4ABT_JOINT_COUNT
INVALID_BODY_ID = 0xFFFFFFFF  # K4ABT_INVALID_BODY_ID

# k4atypes.h enums
RESULT_SUCCEEDED, RESULT_FAILED = 0, 1
WAIT_SUCCEEDED, WAIT_FAILED, WAIT_TIMEOUT = 0, 1, 2
IMAGE_FORMAT_COLOR_MJPG = 0
COLOR_RESOLUTION_OFF = 0
DEPTH_MODES = {"nfov_2x2binned": 1, "nfov_unbinned": 2, "wfov_2x2binned": 3, "wfov_unbinned": 4}
FPS_15, FPS_30 = 1, 2  # K4A_FRAMES_PER_SECOND_5 = 0, _15, _30
WIRED_SYNC_MODE_STANDALONE = 0
# k4abttypes.h (1.1.x) k4abt_tracker_processing_mode_t
PROCESSING_MODES = {"gpu": 0, "cpu": 1, "cuda": 2, "tensorrt": 3, "directml": 4}
SENSOR_ORIENTATIONS = {"default": 0, "clockwise90": 1, "counterclockwise90": 2, "flip180": 3}
# k4abt_joint_confidence_level_t -> our tracking state
CONFIDENCE_TO_STATE = np.array([0, 1, 2, 2], dtype=np.int8)
CONFIDENCE_MEDIUM = 2  # K4ABT_JOINT_CONFIDENCE_MEDIUM
# k4abttypes.h k4abt_joint_id_t: the face joints the face yaw is read from
JOINT_NOSE, JOINT_EAR_LEFT, JOINT_EAR_RIGHT = 27, 29, 31
FACE_MIN_EAR_SPAN = 0.05
"""Metres: ears closer than this on the floor plane (a head seen side-on or a collapsed fit) give no face yaw."""


class K4aDeviceConfiguration(ctypes.Structure):
    """k4atypes.h ``k4a_device_configuration_t`` (36 bytes)."""

    _fields_ = [
        ("color_format", ctypes.c_int32),
        ("color_resolution", ctypes.c_int32),
        ("depth_mode", ctypes.c_int32),
        ("camera_fps", ctypes.c_int32),
        ("synchronized_images_only", ctypes.c_bool),
        ("depth_delay_off_color_usec", ctypes.c_int32),
        ("wired_sync_mode", ctypes.c_int32),
        ("subordinate_delay_off_master_usec", ctypes.c_uint32),
        ("disable_streaming_indicator", ctypes.c_bool),
    ]


class K4aCalibrationExtrinsics(ctypes.Structure):
    _fields_ = [("rotation", ctypes.c_float * 9), ("translation", ctypes.c_float * 3)]


class K4aCalibrationIntrinsics(ctypes.Structure):
    # parameters: the union k4a_calibration_intrinsic_parameters_t, 15 floats either way
    _fields_ = [("type", ctypes.c_int32), ("parameter_count", ctypes.c_uint32), ("parameters", ctypes.c_float * 15)]


class K4aCalibrationCamera(ctypes.Structure):
    _fields_ = [("extrinsics", K4aCalibrationExtrinsics), ("intrinsics", K4aCalibrationIntrinsics),
                ("resolution_width", ctypes.c_int), ("resolution_height", ctypes.c_int),
                ("metric_radius", ctypes.c_float)]


class K4aCalibration(ctypes.Structure):
    """k4atypes.h ``k4a_calibration_t`` (1032 bytes); we only pass it from the device to the tracker."""

    _fields_ = [("depth_camera_calibration", K4aCalibrationCamera),
                ("color_camera_calibration", K4aCalibrationCamera),
                ("extrinsics", (K4aCalibrationExtrinsics * 4) * 4),  # K4A_CALIBRATION_TYPE_NUM = 4
                ("depth_mode", ctypes.c_int32), ("color_resolution", ctypes.c_int32)]


class K4abtJoint(ctypes.Structure):
    """k4abttypes.h ``k4abt_joint_t``: position (mm), orientation (w, x, y, z), confidence level."""

    _fields_ = [("position", ctypes.c_float * 3), ("orientation", ctypes.c_float * 4),
                ("confidence_level", ctypes.c_int32)]


class K4abtSkeleton(ctypes.Structure):
    _fields_ = [("joints", K4abtJoint * JOINT_COUNT)]


class K4abtTrackerConfiguration(ctypes.Structure):
    """k4abttypes.h (1.1.x) ``k4abt_tracker_configuration_t``; passed by value to k4abt_tracker_create."""

    _fields_ = [("sensor_orientation", ctypes.c_int32), ("processing_mode", ctypes.c_int32),
                ("gpu_device_id", ctypes.c_int32), ("model_path", ctypes.c_char_p)]


SKELETON_DTYPE = np.dtype([("p", "<f4", 3), ("q", "<f4", 4), ("c", "<i4")])
assert SKELETON_DTYPE.itemsize == ctypes.sizeof(K4abtJoint) == 32
assert ctypes.sizeof(K4aCalibration) == 1032 and ctypes.sizeof(K4aDeviceConfiguration) == 36

_HANDLE = ctypes.c_void_p
_P = ctypes.POINTER

_SENSOR_HINT = ("Check that the camera is on a USB 3 port with its power supply, that no other program (k4aviewer, "
                "Orbbec Viewer) holds it, and on Linux that a udev rule gives you access (docs/DEVICES.md)")


def orientations_to_kinect_camera(q_wxyz: np.ndarray) -> np.ndarray:
    """k4abt joint orientations ``(..., 4)`` w, x, y, z to Kinect camera axes: ``q_z180 ⊗ q = (−z, −y, x, w)``."""
    q = np.asarray(q_wxyz, dtype=np.float64)
    return np.stack([-q[..., 3], -q[..., 2], q[..., 1], q[..., 0]], axis=-1)


def face_yaw_deg(positions: np.ndarray, confidence: np.ndarray) -> float | None:
    """The face's yaw (degrees, sensor level frame) from k4abt joints ``positions (32, 3)`` Kinect camera
    metres and raw ``confidence (32,)`` levels; None unless the nose and both ears are confidently seen."""
    if (confidence[[JOINT_NOSE, JOINT_EAR_LEFT, JOINT_EAR_RIGHT]] < CONFIDENCE_MEDIUM).any():
        return None
    left, right = positions[[JOINT_EAR_LEFT, JOINT_EAR_RIGHT]] @ CAMERA_TO_BLENDER.T
    if np.hypot(*(left - right)[:2]) < FACE_MIN_EAR_SPAN:
        return None
    return round(float(line_yaw_deg(left, right)), 4)


def body_from_skeleton(body_id: int, skeleton: K4abtSkeleton) -> Body:
    """A ``Body`` (joint set azure_kinect, Kinect camera space, metres) from one ``k4abt_skeleton_t``,
    with its face yaw when the face joints are confidently tracked (``face_yaw_deg``)."""
    raw = np.frombuffer(skeleton, dtype=SKELETON_DTYPE, count=JOINT_COUNT)
    states = CONFIDENCE_TO_STATE[np.clip(raw["c"], 0, 3)]
    # float32 millimetres from the SDK; metres rounded to a micrometre (no float32 noise digits in the JSON)
    positions = np.round(azure_to_kinect_camera(raw["p"].astype(np.float64)), 6)
    positions[states == NOT_TRACKED] = np.nan
    return Body(id=str(body_id), positions=positions, states=states,
                orientations=np.round(orientations_to_kinect_camera(raw["q"]), 7),
                face_yaw=face_yaw_deg(positions, raw["c"]))


class _K4a:
    """The k4a and k4abt entry points we use, with their prototypes from k4a.h and k4abt.h."""

    def __init__(self, k4a: ctypes.CDLL, k4a_name: str, k4abt: ctypes.CDLL, k4abt_name: str):
        b = _native.bind
        self.get_installed_count = b(k4a, "k4a_device_get_installed_count", ctypes.c_uint32, [], what=k4a_name)
        self.device_open = b(k4a, "k4a_device_open", ctypes.c_int, [ctypes.c_uint32, _P(_HANDLE)], what=k4a_name)
        self.device_close = b(k4a, "k4a_device_close", None, [_HANDLE], what=k4a_name)
        self.get_calibration = b(k4a, "k4a_device_get_calibration", ctypes.c_int,
                                 [_HANDLE, ctypes.c_int, ctypes.c_int, _P(K4aCalibration)], what=k4a_name)
        self.start_cameras = b(k4a, "k4a_device_start_cameras", ctypes.c_int,
                               [_HANDLE, _P(K4aDeviceConfiguration)], what=k4a_name)
        self.stop_cameras = b(k4a, "k4a_device_stop_cameras", None, [_HANDLE], what=k4a_name)
        self.get_capture = b(k4a, "k4a_device_get_capture", ctypes.c_int, [_HANDLE, _P(_HANDLE), ctypes.c_int32],
                             what=k4a_name)
        self.capture_release = b(k4a, "k4a_capture_release", None, [_HANDLE], what=k4a_name)
        self.tracker_create = b(k4abt, "k4abt_tracker_create", ctypes.c_int,
                                [_P(K4aCalibration), K4abtTrackerConfiguration, _P(_HANDLE)], what=k4abt_name)
        self.tracker_destroy = b(k4abt, "k4abt_tracker_destroy", None, [_HANDLE], what=k4abt_name)
        self.tracker_shutdown = b(k4abt, "k4abt_tracker_shutdown", None, [_HANDLE], what=k4abt_name)
        self.enqueue_capture = b(k4abt, "k4abt_tracker_enqueue_capture", ctypes.c_int,
                                 [_HANDLE, _HANDLE, ctypes.c_int32], what=k4abt_name)
        self.pop_result = b(k4abt, "k4abt_tracker_pop_result", ctypes.c_int, [_HANDLE, _P(_HANDLE), ctypes.c_int32],
                            what=k4abt_name)
        self.frame_release = b(k4abt, "k4abt_frame_release", None, [_HANDLE], what=k4abt_name)
        self.num_bodies = b(k4abt, "k4abt_frame_get_num_bodies", ctypes.c_uint32, [_HANDLE], what=k4abt_name)
        self.body_skeleton = b(k4abt, "k4abt_frame_get_body_skeleton", ctypes.c_int,
                               [_HANDLE, ctypes.c_uint32, _P(K4abtSkeleton)], what=k4abt_name)
        self.body_id = b(k4abt, "k4abt_frame_get_body_id", ctypes.c_uint32, [_HANDLE, ctypes.c_uint32],
                         what=k4abt_name)
        self.timestamp_usec = b(k4abt, "k4abt_frame_get_device_timestamp_usec", ctypes.c_uint64, [_HANDLE],
                                what=k4abt_name)


def _default_names(base: str, versions: tuple[str, ...]) -> list[str]:
    if _native.IS_WINDOWS:
        return [f"{base}.dll"]
    names = [f"lib{base}.so{v}" for v in versions]
    found = ctypes.util.find_library(base)
    return names + ([found] if found else [])


class AzureSource(Source):
    """Live Azure Kinect / Orbbec Femto bodies (32 joints) through k4a + k4abt."""

    name = "azure"

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_lib_option(parser)
        parser.add_argument("--k4abt-lib", default=None, metavar="PATH",
                            help=f"azure: the k4abt library (default ${K4ABT_LIB_ENV} or k4abt)")
        parser.add_argument("--device-index", type=int, default=0, help="azure: which installed camera (0 = first)")
        parser.add_argument("--depth-mode", choices=sorted(DEPTH_MODES), default="nfov_unbinned",
                            help="azure: depth camera mode (wfov_unbinned runs at 15 fps)")
        parser.add_argument("--processing-mode", choices=sorted(PROCESSING_MODES), default=None,
                            help="azure: body tracker back end (default: directml on Windows, cuda elsewhere)")
        parser.add_argument("--gpu-device-id", type=int, default=0, help="azure: GPU for the body tracker")
        parser.add_argument("--model-path", default=None, help="azure: a body tracking model file other than the SDK's")
        parser.add_argument("--sensor-orientation", choices=sorted(SENSOR_ORIENTATIONS), default="default",
                            help="azure: how the camera is mounted")
        parser.add_argument("--no-swap-when-back-facing", dest="swap_when_back_facing", action="store_false",
                            help="azure: k4abt does not swap left/right when the back faces the camera (docs/DESIGN.md#turning-filter)")
        add_first_frame_timeout(parser)

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        def g(name, default):  # the parser's defaults, also for a bare Namespace (tests, other callers)
            return getattr(args, name, default)

        self.device_index = int(g("device_index", 0))
        depth = g("depth_mode", "nfov_unbinned")
        if depth not in DEPTH_MODES:
            raise ConfigError(f"--depth-mode {depth!r}: use one of {', '.join(sorted(DEPTH_MODES))}")
        self.depth_mode = DEPTH_MODES[depth]
        mode = g("processing_mode", None) or ("directml" if _native.IS_WINDOWS else "cuda")
        if mode not in PROCESSING_MODES:
            raise ConfigError(f"--processing-mode {mode!r}: use one of {', '.join(sorted(PROCESSING_MODES))}")
        self.processing_mode = PROCESSING_MODES[mode]
        self.sensor_orientation = SENSOR_ORIENTATIONS[g("sensor_orientation", "default")]
        self.gpu_device_id = int(g("gpu_device_id", 0))
        model = g("model_path", None)
        if model is not None and not os.path.isfile(model):
            raise ConfigError(f"--model-path {model}: no such file")
        self._model_path = None if model is None else os.fsencode(model)
        self.swaps = bool(g("swap_when_back_facing", True))
        self.first_frame_timeout = float(g("first_frame_timeout", 5.0))
        self.fps = 15.0 if depth == "wfov_unbinned" else 30.0
        self.wait_ms = 200
        self._api: _K4a | None = None
        self._device = _HANDLE()
        self._tracker = _HANDLE()
        self._started = False
        self._stop = threading.Event()
        self._lock = threading.Lock()  # held by the frames thread around each capture/track round
        self._wake_lock = threading.Lock()  # guards the tracker handle between shutdown (any thread) and destroy
        self._t0: int | None = None
        self._seq = 0
        self.dropped_captures = 0

    # ------------------------------------------------------------ lifecycle

    def open(self) -> TakeHeader:
        k4a, k4a_name = _native.load_library(
            getattr(self.args, "lib", None), env_var=K4A_LIB_ENV, default_names=_default_names("k4a", (".1.4", ".1")),
            what="the Azure Kinect Sensor SDK (k4a)",
            install_hint="Install the Azure Kinect Sensor SDK 1.4 (or, for an Orbbec Femto, the OrbbecSDK K4A Wrapper)")
        k4abt, k4abt_name = _native.load_library(
            getattr(self.args, "k4abt_lib", None), env_var=K4ABT_LIB_ENV,
            default_names=_default_names("k4abt", (".1.1", ".1")), what="the Azure Kinect Body Tracking SDK (k4abt)",
            install_hint="Install the Azure Kinect Body Tracking SDK 1.1 and its GPU runtime (CUDA/cuDNN or DirectML)")
        api = _K4a(k4a, k4a_name, k4abt, k4abt_name)
        self._api = api
        try:
            count = api.get_installed_count()
            if count == 0:
                raise DeviceError(f"no Azure Kinect or Orbbec Femto camera found by {k4a_name}. {_SENSOR_HINT}")
            if not 0 <= self.device_index < count:
                raise ConfigError(f"--device-index {self.device_index}: only {count} camera(s) are installed")
            if api.device_open(self.device_index, ctypes.byref(self._device)) != RESULT_SUCCEEDED \
                    or not self._device.value:
                self._device = _HANDLE()
                raise DeviceError(f"k4a_device_open({self.device_index}) failed. {_SENSOR_HINT}")
            calibration = K4aCalibration()
            if api.get_calibration(self._device, self.depth_mode, COLOR_RESOLUTION_OFF,
                                   ctypes.byref(calibration)) != RESULT_SUCCEEDED:
                raise DeviceError("k4a_device_get_calibration failed: the camera's calibration could not be read; "
                                  "update its firmware with the SDK's AzureKinectFirmwareTool")
            config = K4aDeviceConfiguration(
                color_format=IMAGE_FORMAT_COLOR_MJPG, color_resolution=COLOR_RESOLUTION_OFF,
                depth_mode=self.depth_mode, camera_fps=FPS_15 if self.fps == 15.0 else FPS_30,
                synchronized_images_only=False, depth_delay_off_color_usec=0,
                wired_sync_mode=WIRED_SYNC_MODE_STANDALONE, subordinate_delay_off_master_usec=0,
                disable_streaming_indicator=False)
            if api.start_cameras(self._device, ctypes.byref(config)) != RESULT_SUCCEEDED:
                raise DeviceError(f"k4a_device_start_cameras failed (depth mode {self.depth_mode}). {_SENSOR_HINT}")
            self._started = True
            tracker_config = K4abtTrackerConfiguration(
                sensor_orientation=self.sensor_orientation, processing_mode=self.processing_mode,
                gpu_device_id=self.gpu_device_id, model_path=self._model_path)
            if api.tracker_create(ctypes.byref(calibration), tracker_config,
                                  ctypes.byref(self._tracker)) != RESULT_SUCCEEDED or not self._tracker.value:
                self._tracker = _HANDLE()
                raise DeviceError("k4abt_tracker_create failed: the body tracker could not start. Check the Body "
                                  "Tracking SDK's GPU runtime (CUDA/cuDNN on Linux, DirectML on Windows) or try "
                                  "--processing-mode cpu; only one tracker may exist per process")
        except BaseException:
            self._release_all()
            raise
        return TakeHeader(joint_set="azure_kinect", fps=self.fps, source=self.name, space="kinect_camera",
                          swaps_when_back_facing=self.swaps,
                          sensor={"sdk": "k4a + k4abt", "library": k4a_name, "body_tracking": k4abt_name})

    def frames(self) -> Iterator[Frame]:
        started = time.monotonic()
        try:
            while not self._stop.is_set():
                with self._lock:
                    if self._api is None or not self._tracker.value:
                        return
                    frame = self._step()
                if frame is not None:
                    yield frame
                elif self._t0 is None and time.monotonic() - started > self.first_frame_timeout:
                    raise DeviceError(f"the camera opened but sent no body frame within {self.first_frame_timeout:g} "
                                      f"s. {_SENSOR_HINT}")
        finally:
            self._release_all()

    def close(self) -> None:
        self._stop.set()
        with self._wake_lock:  # wakes a pop_result/enqueue blocked in the frames thread (allowed by k4abt.h)
            if self._api is not None and self._tracker.value:
                self._api.tracker_shutdown(self._tracker)
        self._release_all()

    def command(self, name: str, args: dict) -> dict:
        if name == "recalibrate_floor":
            raise DeviceError("k4abt reports no floor plane: the floor is estimated from the feet downstream")
        return super().command(name, args)

    def stats(self) -> dict:
        """Counters for the reader's ``stats`` command."""
        return {"frames": self._seq, "dropped_captures": self.dropped_captures}

    def _release_all(self) -> None:
        with self._lock, self._wake_lock:
            api = self._api
            if api is None:
                return
            if self._tracker.value:
                api.tracker_shutdown(self._tracker)
                api.tracker_destroy(self._tracker)
                self._tracker = _HANDLE()
            if self._device.value:
                if self._started:
                    api.stop_cameras(self._device)
                    self._started = False
                api.device_close(self._device)
                self._device = _HANDLE()
            self._api = None

    # ------------------------------------------------------------ frames

    def _step(self) -> Frame | None:
        """One capture → tracker → body frame round; None when a wait timed out."""
        api = self._api
        assert api is not None
        capture = _HANDLE()
        wr = api.get_capture(self._device, ctypes.byref(capture), self.wait_ms)
        if wr == WAIT_TIMEOUT:
            return None
        if wr != WAIT_SUCCEEDED:
            raise DeviceError(f"k4a_device_get_capture failed (result {wr}): the camera stopped streaming — "
                              f"unplugged or out of USB bandwidth. {_SENSOR_HINT}")
        try:
            wr = api.enqueue_capture(self._tracker, capture, self.wait_ms)
        finally:
            api.capture_release(capture)
        if wr == WAIT_TIMEOUT:
            self.dropped_captures += 1  # the tracker's queue is full; the next pop still drains it
        elif wr != WAIT_SUCCEEDED:
            if self._stop.is_set():
                return None
            raise DeviceError(f"k4abt_tracker_enqueue_capture failed (result {wr}): the body tracker stopped")
        body_frame = _HANDLE()
        wr = api.pop_result(self._tracker, ctypes.byref(body_frame), self.wait_ms)
        if wr == WAIT_TIMEOUT:
            return None
        if wr != WAIT_SUCCEEDED:
            if self._stop.is_set():
                return None
            raise DeviceError(f"k4abt_tracker_pop_result failed (result {wr}): the body tracker stopped")
        try:
            return self._read(body_frame)
        finally:
            api.frame_release(body_frame)

    def _read(self, body_frame: ctypes.c_void_p) -> Frame:
        api = self._api
        assert api is not None
        usec = int(api.timestamp_usec(body_frame))
        bodies = []
        for i in range(int(api.num_bodies(body_frame))):
            body_id = int(api.body_id(body_frame, i))
            skeleton = K4abtSkeleton()
            if body_id == INVALID_BODY_ID or api.body_skeleton(body_frame, i,
                                                               ctypes.byref(skeleton)) != RESULT_SUCCEEDED:
                continue  # the SDK reports a body it cannot describe: leave it out of this frame
            bodies.append(body_from_skeleton(body_id, skeleton))
        if self._t0 is None:
            self._t0 = usec
        frame = Frame(t=(usec - self._t0) / 1e6, seq=self._seq, bodies=bodies)
        self._seq += 1
        return frame


SOURCE = AzureSource
