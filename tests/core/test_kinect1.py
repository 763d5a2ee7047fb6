"""Kinect for Xbox 360: USB control-transfer encoding and state parsing (fake pyusb device), SDK 1.8 skeletons
(compiled Kinect10 stand-in), and the reader commands."""

from __future__ import annotations

import argparse
import ctypes
import struct

import numpy as np
import pytest

from kinect_retarget.errors import ConfigError, DeviceError
from kinect_retarget.reader.sources import kinect1
from tests.standins.build import compile_standin, kinect10_scene, write_kinect10_frames


class FakeUsbError(Exception):
    def __init__(self, errno, text):
        super().__init__(f"[Errno {errno}] {text}")
        self.errno = errno


class FakeMotor:
    """A pyusb-like device that records every ctrl_transfer and answers state reads with ``state``."""

    def __init__(self, state=bytes(10), error=None):
        self.calls, self.state, self.error = [], state, error

    def ctrl_transfer(self, bmRequestType, bRequest, wValue=0, wIndex=0, data_or_wLength=None, timeout=None):
        self.calls.append((bmRequestType, bRequest, wValue, wIndex, data_or_wLength, timeout))
        if self.error is not None:
            raise self.error
        return self.state if bmRequestType & 0x80 else 0


def _state_bytes(ax, ay, az, tilt_half_degrees, status):
    return bytes([0, 0]) + struct.pack(">hhh", ax, ay, az) + struct.pack("bB", tilt_half_degrees, status)


@pytest.mark.parametrize("degrees, w_value", [
    (10, 20), (-10, 0xFFEC), (0, 0), (15.5, 31), (31, 62), (45, 62), (-31, 0xFFC2), (-90, 0xFFC2), (-0.5, 0xFFFF),
])
def test_tilt_encoding(degrees, w_value):
    assert kinect1.tilt_request(degrees) == (0x40, 0x31, w_value, 0)


def test_tilt_rejects_nan():
    with pytest.raises(ConfigError, match="between -31 and 31"):
        kinect1.tilt_request(float("nan"))


@pytest.mark.parametrize("option, w_value", [
    ("off", 0), ("green", 1), ("red", 2), ("yellow", 3), ("blink-green", 4), ("Blink Red Yellow", 6), (3, 3),
])
def test_led_encoding(option, w_value):
    assert kinect1.led_request(option) == (0x40, 0x06, w_value, 0)


@pytest.mark.parametrize("bad", ["purple", 5, 7, -1])
def test_led_rejects_unknown_options(bad):
    with pytest.raises(ConfigError, match="LED option"):
        kinect1.led_request(bad)


def test_state_parsing():
    s = kinect1.parse_state(_state_bytes(-12, 819, -300, -30, 0x04))
    assert s.accelerometer_raw == (-12, 819, -300)
    assert s.accelerometer_ms2 == pytest.approx((-12 / 819 * 9.80665, 9.80665, -300 / 819 * 9.80665))
    assert s.tilt_degrees == -15.0 and s.tilt_status == "moving"
    assert kinect1.parse_state(_state_bytes(0, 0, 0, 40, 0x01)).tilt_status == "limit"
    unknown = kinect1.parse_state(_state_bytes(0, 0, 0, -128, 0x00))
    assert unknown.tilt_degrees is None and unknown.tilt_status == "stopped"
    assert kinect1.parse_state(_state_bytes(0, 0, 0, 0, 0x07)).tilt_status == "unknown (0x07)"
    with pytest.raises(DeviceError, match="expected 10 bytes, got 4"):
        kinect1.parse_state(bytes(4))


def test_motor_sends_the_requests_libfreenect_documents():
    dev = FakeMotor(state=_state_bytes(100, -200, 300, 8, 0))
    motor = kinect1.Kinect1Motor(dev)
    assert motor.set_tilt(-20.3) == -20.5  # round(-40.6) = -41 half-degrees
    assert motor.set_led("red") == 2
    state = motor.state()
    assert dev.calls == [(0x40, 0x31, (-41) & 0xFFFF, 0, None, 1000), (0x40, 0x06, 2, 0, None, 1000),
                         (0xC0, 0x32, 0, 0, 10, 1000)]
    assert state.tilt_degrees == 4.0 and state.accelerometer_raw == (100, -200, 300)


def test_usb_errors_become_device_errors_that_say_what_to_do():
    with pytest.raises(DeviceError, match="udev rule"):
        kinect1.Kinect1Motor(FakeMotor(error=FakeUsbError(13, "Access denied"))).set_tilt(5)
    with pytest.raises(DeviceError, match="Zadig"):
        kinect1.Kinect1Motor(FakeMotor(error=NotImplementedError())).state()
    with pytest.raises(DeviceError, match="LED failed: \\[Errno 19\\] No such device"):
        kinect1.Kinect1Motor(FakeMotor(error=FakeUsbError(19, "No such device"))).set_led(1)


def _args(**kw):
    ns = argparse.Namespace(lib=None, motor_only=False, motor_index=0, no_motor=False, first_frame_timeout=1.0)
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_reader_commands_reach_the_motor(monkeypatch):
    dev = FakeMotor(state=_state_bytes(0, 819, 0, -4, 0))
    monkeypatch.setattr(kinect1.Kinect1Motor, "find", classmethod(lambda cls, index=0: cls(dev)))
    source = kinect1.Kinect1Source(_args(motor_only=True))
    header = source.open()
    assert header.joint_set == "kinect_v1" and header.sensor["motor"] is True
    assert source.command("tilt", {"degrees": 12.5}) == {"tilt_degrees": 12.5}
    assert source.command("led", {"option": "blink_green"}) == {"led": 4}
    assert source.command("state", {}) == {"accelerometer_raw": [0, 819, 0], "accelerometer_ms2": [0.0, 9.8066, 0.0],
                                           "tilt_degrees": -2.0, "tilt_status": "stopped"}
    assert [c[:3] for c in dev.calls] == [(0x40, 0x31, 25), (0x40, 0x06, 4), (0xC0, 0x32, 0)]
    with pytest.raises(ConfigError, match="degrees"):
        source.command("tilt", {})
    with pytest.raises(ConfigError, match="does not understand command 'zoom'"):
        source.command("zoom", {})
    source.close()
    assert list(source.frames()) == []  # motor only: no frames, ends once closed


def test_without_the_sdk_it_says_skeletons_need_windows(monkeypatch):
    monkeypatch.delenv(kinect1.LIB_ENV, raising=False)
    if kinect1._native.IS_WINDOWS:
        pytest.skip("on Windows the real SDK may be installed")
    source = kinect1.Kinect1Source(_args(no_motor=True))
    with pytest.raises(DeviceError, match="SDK 1.8.*Windows only.*--motor-only"):
        source.open()


def test_motor_only_without_a_motor_on_this_machine():
    with pytest.raises(DeviceError, match="no Kinect for Xbox 360 motor|cannot reach the Kinect v1 motor"):
        kinect1.Kinect1Source(_args(motor_only=True)).open()


@pytest.fixture(scope="module")
def nui_standin(tmp_path_factory):
    return compile_standin("kinect10_standin.c", tmp_path_factory.mktemp("kinect10"))


def test_skeleton_layout_matches_the_standin(nui_standin):
    lib = ctypes.CDLL(str(nui_standin))
    lib.standin_sizeof.restype = ctypes.c_long
    lib.standin_sizeof.argtypes = [ctypes.c_char_p]
    assert lib.standin_sizeof(b"NUI_SKELETON_DATA") == ctypes.sizeof(kinect1.NuiSkeletonData)
    assert lib.standin_sizeof(b"NUI_SKELETON_FRAME") == ctypes.sizeof(kinect1.NuiSkeletonFrame)
    assert lib.standin_sizeof(b"SkeletonData") == kinect1.NuiSkeletonFrame.SkeletonData.offset
    assert lib.standin_sizeof(b"eSkeletonPositionTrackingState") == \
        kinect1.NuiSkeletonData.eSkeletonPositionTrackingState.offset


def test_sdk_skeletons_come_through(nui_standin, tmp_path, monkeypatch):
    scene = kinect10_scene(limit=40)
    monkeypatch.setenv("KINECT10_STANDIN_FRAMES", str(write_kinect10_frames(tmp_path / "f.txt", scene)))
    log = tmp_path / "calls.log"
    monkeypatch.setenv("KINECT10_STANDIN_LOG", str(log))
    monkeypatch.delenv("KINECT10_STANDIN_FAIL", raising=False)
    source = kinect1.Kinect1Source(_args(lib=str(nui_standin), no_motor=True))
    header = source.open()
    assert header.joint_set == "kinect_v1" and header.swaps
    frames = []
    for frame in source.frames():
        frames.append(frame)
        if len(frames) == len(scene):
            source.close()
    assert [f.t for f in frames] == pytest.approx([(s["ms"] - scene[0]["ms"]) / 1000 for s in scene])
    for frame, want in zip(frames, scene):
        (body,) = frame.bodies  # the POSITION_ONLY skeleton is left out
        exp = want["skeletons"][0]
        assert body.id == "17" and body.clipped == exp["quality"]
        np.testing.assert_array_equal(body.states, exp["s"])
        seen = exp["s"] > 0
        np.testing.assert_allclose(body.positions[seen], exp["p"][seen], atol=2e-6)
    assert frames[0].meta == {"floor": pytest.approx(list(scene[0]["floor"]), abs=1e-6)}
    assert all(f.meta is None for f in frames[1:])  # sent again only when it changes
    assert source.command("recalibrate_floor", {}) == {"floor": pytest.approx(list(scene[0]["floor"]), abs=1e-6)}
    assert source.stats() == {"frames": len(scene), "motor": False, "skeletons": False}
    assert log.read_text().splitlines() == ["NuiInitialize", "NuiSkeletonTrackingEnable", "NuiShutdown"]


def test_sdk_failures_are_device_errors(nui_standin, tmp_path, monkeypatch):
    monkeypatch.setenv("KINECT10_STANDIN_FRAMES", str(write_kinect10_frames(tmp_path / "f.txt", kinect10_scene(3))))
    monkeypatch.setenv("KINECT10_STANDIN_FAIL", "NuiInitialize")
    with pytest.raises(DeviceError, match="NuiInitialize failed with HRESULT 0x8007048F \\(E_NUI_DEVICE_NOT_CONNECTED"):
        kinect1.Kinect1Source(_args(lib=str(nui_standin), no_motor=True)).open()
    monkeypatch.setenv("KINECT10_STANDIN_FAIL", "NuiSkeletonTrackingEnable")
    with pytest.raises(DeviceError, match="NuiSkeletonTrackingEnable failed"):
        kinect1.Kinect1Source(_args(lib=str(nui_standin), no_motor=True)).open()
    with pytest.raises(ConfigError, match="leave nothing to do"):
        kinect1.Kinect1Source(_args(motor_only=True, no_motor=True))


def test_through_the_real_reader_subprocess(nui_standin, tmp_path):
    from tests.standins.build import run_reader

    scene = kinect10_scene(limit=15)
    frames_file = write_kinect10_frames(tmp_path / "f.txt", scene)
    messages, code, err = run_reader(["--source", "kinect1", "--lib", str(nui_standin), "--no-motor"],
                                     {"KINECT10_STANDIN_FRAMES": str(frames_file)}, until_frames=len(scene))
    assert code == 0, err
    assert messages[0]["type"] == "hello" and messages[0]["joint_set"] == "kinect_v1"
    assert len([m for m in messages if m["type"] == "frame"]) == len(scene)


def test_reader_subprocess_motor_only_without_a_motor_says_so():
    from tests.standins.build import run_reader

    messages, code, err = run_reader(["--source", "kinect1", "--motor-only"], {}, until_frames=1)
    assert code == 2, err
    assert "Kinect" in [m for m in messages if m["type"] == "error"][0]["message"]


# ------------------------------------------------------------------ model 1473 / Kinect for Windows


class FakeAudio:
    """The audio device of a Kinect 1473 / Kinect for Windows with its firmware running: the bulk protocol of
    libfreenect tilt.c (commands on 0x01, answers on 0x81)."""

    def __init__(self, product=0x02AD, interfaces=2, accel=(10, -819, 70000), tilt=-7, status=0, magic=0x0A6FE000):
        self.idVendor, self.idProduct = 0x045E, product
        self.interfaces, self.accel, self.tilt, self.status, self.magic = interfaces, accel, tilt, status, magic
        self.written = []
        self.answers = []

    def get_active_configuration(self):
        return argparse.Namespace(bNumInterfaces=self.interfaces)

    def write(self, endpoint, data, timeout=None):
        assert endpoint == 0x01
        data = bytes(data)
        self.written.append(data)
        magic, tag, arg1, cmd = struct.unpack("<4I", data[:16])
        assert magic == 0x06022009
        if cmd == 0x8032:
            assert len(data) == 16 and arg1 == 0x68
            body = struct.pack("<4I", 0, 0, 0, 0) + struct.pack("<4i", *self.accel, self.tilt)
            self.answers.append(body + bytes(104 - len(body)))
        self.answers.append(struct.pack("<3I", self.magic, tag, self.status))
        return len(data)

    def read(self, endpoint, size, timeout=None):
        assert endpoint == 0x81
        return self.answers.pop(0)


class FakeCamera:
    def __init__(self, product=0x02AE, bcd=0x0110):
        self.idVendor, self.idProduct, self.bcdDevice = 0x045E, product, bcd


def _lister(*devices):
    return lambda product: [d for d in devices if d.idProduct == product]


def test_model_1473_motor_led_and_state_through_the_audio_device():
    audio = FakeAudio()
    motor = kinect1.find_motor(_lister(FakeCamera(0x02AE, bcd=0x0110), audio))
    assert isinstance(motor, kinect1.Kinect1AudioMotor) and motor.model == "Kinect for Xbox 360 model 1473"
    assert motor.set_tilt(12.6) == 13.0
    assert motor.set_tilt(-40) == -31.0
    assert motor.set_led("red") == 4 and motor.set_led("yellow") == 3 and motor.set_led(4) == 2
    state = motor.state()
    cmds = [struct.unpack(f"<{len(w) // 4}I", w) for w in audio.written]
    assert cmds[0] == (0x06022009, 0, 0, 0x803B, 13)
    assert cmds[1] == (0x06022009, 1, 0, 0x803B, (-31) & 0xFFFFFFFF)
    assert cmds[2][3:] == (0x10, 4) and cmds[3][3:] == (0x10, 3) and cmds[4][3:] == (0x10, 2)
    assert cmds[5] == (0x06022009, 5, 0x68, 0x8032)
    # 70000 keeps its low 16 bits, as libfreenect's (int16_t) cast does
    assert state.accelerometer_raw == (10, -819, 70000 - 65536) and state.tilt_degrees == -7.0
    assert state.accelerometer_ms2[1] == pytest.approx(-9.80665)
    with pytest.raises(ConfigError, match="not available on a Kinect for Xbox 360 model 1473"):
        motor.set_led("blink_red_yellow")


def test_kinect_for_windows_and_a_bad_reply():
    audio = FakeAudio(product=0x02C3, status=1)
    motor = kinect1.find_motor(_lister(FakeCamera(0x02BF), audio))
    assert motor.model == "Kinect for Windows"
    with pytest.raises(DeviceError, match="Kinect for Windows tilt: the device refused the command"):
        motor.set_tilt(5)
    bad = kinect1.find_motor(_lister(FakeCamera(0x02BF), FakeAudio(product=0x02BE, magic=0x12345678)))
    with pytest.raises(DeviceError, match="bad reply magic 0x12345678"):
        bad.set_led("green")


def test_model_1414_still_uses_its_motor_device():
    device = FakeMotor(state=_state_bytes(0, 819, 0, 10, 0))
    device.idProduct = 0x02B0
    motor = kinect1.find_motor(_lister(FakeCamera(0x02AE, bcd=267), device, FakeAudio()))
    assert isinstance(motor, kinect1.Kinect1Motor) and motor.state().tilt_degrees == 5.0
    assert kinect1.kinect1_model(FakeCamera(0x02AE, bcd=267)) == "Kinect for Xbox 360 model 1414"


@pytest.mark.parametrize("devices, words", [
    ((FakeCamera(0x02AE, bcd=0x0110), FakeAudio(interfaces=1)), "model 1473.*no firmware loaded"),
    ((FakeCamera(0x02BF), FakeAudio(product=0x02BB)), "Kinect for Windows.*beta SDK firmware"),
    ((FakeCamera(0x02BF),), "Kinect for Windows.*audio device .* is not attached"),
    ((), "no Kinect for Xbox 360 motor"),
])
def test_without_a_usable_motor_the_message_names_the_model_and_what_works(devices, words):
    with pytest.raises(DeviceError, match=words) as e:
        kinect1.find_motor(_lister(*devices))
    if devices:
        assert "skeletons through the Kinect SDK 1.8 still work" in str(e.value)
