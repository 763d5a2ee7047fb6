"""The Kinect v2 source end to end against the compiled Kinect20 stand-in: layouts, call order, frames, errors."""

from __future__ import annotations

import argparse
import ctypes

import numpy as np
import pytest

from kinect_retarget.errors import DeviceError
from kinect_retarget.reader.sources import kinect2
from tests.standins.build import BODY_IDS, compile_standin, kinect20_scene, write_kinect20_frames
from tests.standins.build import collect_frames as _collect, standin_calls as _calls


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    return compile_standin("kinect20_standin.c", tmp_path_factory.mktemp("kinect20"))


@pytest.fixture
def lib(standin, tmp_path, monkeypatch):
    """The loaded stand-in, reset, logging to a fresh file; no failure injected."""
    handle = ctypes.CDLL(str(standin))
    handle.standin_reset()
    handle.standin_live_objects.restype = ctypes.c_long
    log = tmp_path / "calls.log"
    monkeypatch.setenv("KINECT20_STANDIN_LOG", str(log))
    monkeypatch.delenv("KINECT20_STANDIN_FAIL", raising=False)
    handle.log_path = log
    handle.so_path = standin
    return handle


def _args(lib, **kw):
    return argparse.Namespace(lib=str(lib.so_path), first_frame_timeout=kw.get("timeout", 2.0), poll_ms=1.0)


def test_vtable_slots_and_struct_offsets_match_the_standin(lib):
    lib.standin_vtable_index.restype = ctypes.c_int
    lib.standin_vtable_index.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
    for iface, methods in kinect2.VTABLE.items():
        for method, (slot, _, _) in methods.items():
            assert lib.standin_vtable_index(iface.encode(), method.encode()) == slot, (iface, method)
    lib.standin_offsetof.restype = ctypes.c_long
    lib.standin_offsetof.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
    for struct in (kinect2.Joint, kinect2.JointOrientation, kinect2.Vector4, kinect2.CameraSpacePoint):
        name = struct.__name__.encode()
        assert lib.standin_offsetof(name, b"sizeof") == ctypes.sizeof(struct)
        for field, _ in struct._fields_:
            assert lib.standin_offsetof(name, field.encode()) == getattr(struct, field).offset, (struct, field)


def test_real_take_comes_through_with_two_bodies(lib, tmp_path, monkeypatch, rng):
    scene = kinect20_scene(rng, limit=60)
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(write_kinect20_frames(tmp_path / "f.txt", scene)))
    live_before = lib.standin_live_objects()
    source = kinect2.Kinect2Source(_args(lib))
    header = source.open()
    assert (header.joint_set, header.space, header.swaps) == ("kinect_v2", "kinect_camera", True)
    assert header.floor == pytest.approx(scene[0]["floor"], abs=1e-6)
    frames = _collect(source, len(scene))
    assert source.command("recalibrate_floor", {}) == {"floor": pytest.approx(list(scene[0]["floor"]), abs=1e-6)}
    assert source.stats()["frames"] == len(scene)
    assert [f.seq for f in frames] == list(range(len(scene)))
    t0 = scene[0]["ticks"]
    assert [f.t for f in frames] == pytest.approx([(s["ticks"] - t0) / 1e7 for s in scene], abs=1e-9)
    assert frames[0].meta == {"floor": pytest.approx(list(scene[0]["floor"]), abs=1e-6)}
    assert all(f.meta is None for f in frames[1:])  # the floor did not change
    for frame, want in zip(frames, scene):
        assert [b.id for b in frame.bodies] == [str(b["id"]) for b in want["bodies"]]
        for got, exp in zip(frame.bodies, want["bodies"]):
            np.testing.assert_array_equal(got.states, exp["s"])
            seen = exp["s"] > 0
            np.testing.assert_allclose(got.positions[seen], exp["p"][seen], atol=2e-6)
            assert np.isnan(got.positions[~seen]).all()
            np.testing.assert_allclose(got.orientations, exp["q"], atol=1e-6)  # x,y,z,w on the wire -> w,x,y,z
            assert got.hands == tuple(exp["hands"]) and got.clipped == exp["clipped"]
    assert {b.id for f in frames for b in f.bodies} == {str(i) for i in BODY_IDS}  # > 2**53, exact
    calls = _calls(lib)
    assert calls[:5] == ["GetDefaultKinectSensor", "IKinectSensor::Open", "IKinectSensor::get_BodyFrameSource",
                         "IBodyFrameSource::OpenReader", "IBodyFrameSource::Release"]
    assert not [c for c in calls if c.startswith("UNEXPECTED")]
    assert calls[-2:] == ["IKinectSensor::Close", "IKinectSensor::Release"]
    assert calls.count("IBody::Release") == 6  # our six IBody pointers
    assert calls.count("IBodyFrame::Release") == len(scene)  # each acquired frame released
    assert lib.standin_live_objects() == live_before  # every COM object released


def test_frames_without_bodies_are_empty_frames(lib, tmp_path, monkeypatch):
    scene = [dict(ticks=1000 + 333_333 * i, floor=(0, 1, 0, 0.7), bodies=[]) for i in range(4)]
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(write_kinect20_frames(tmp_path / "f.txt", scene)))
    source = kinect2.Kinect2Source(_args(lib))
    source.open()
    frames = _collect(source, 4)
    assert [f.bodies for f in frames] == [[]] * 4
    assert frames[-1].t == pytest.approx(0.1, abs=1e-6)


@pytest.mark.parametrize("fail, words", [
    ("GetDefaultKinectSensor", "GetDefaultKinectSensor failed with HRESULT 0x80004005 (E_FAIL"),
    ("no_sensor", "found no Kinect v2 sensor"),
    ("Open", "IKinectSensor::Open failed with HRESULT 0x80004005"),
    ("get_BodyFrameSource", "IKinectSensor::get_BodyFrameSource failed"),
    ("OpenReader", "IBodyFrameSource::OpenReader failed"),
    ("unavailable", "sent no body frame within 0.2 s; the SDK reports it as not available"),
])
def test_open_failures_are_device_errors_that_release_everything(lib, tmp_path, monkeypatch, rng, fail, words):
    frames_file = write_kinect20_frames(tmp_path / "f.txt", kinect20_scene(rng, 5))
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(frames_file))
    monkeypatch.setenv("KINECT20_STANDIN_FAIL", fail)
    live_before = lib.standin_live_objects()
    source = kinect2.Kinect2Source(_args(lib, timeout=0.2))
    with pytest.raises(DeviceError) as err:
        source.open()
    assert words in str(err.value)
    assert "USB 3.0" in str(err.value)  # says what to check
    assert lib.standin_live_objects() == live_before


def test_sensor_failing_mid_stream_stops_with_a_device_error(lib, tmp_path, monkeypatch, rng):
    frames_file = write_kinect20_frames(tmp_path / "f.txt", kinect20_scene(rng, 20))
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(frames_file))
    monkeypatch.setenv("KINECT20_STANDIN_FAIL", "AcquireLatestFrame:5")
    live_before = lib.standin_live_objects()
    source = kinect2.Kinect2Source(_args(lib))
    source.open()
    got = []
    with pytest.raises(DeviceError, match="AcquireLatestFrame failed with HRESULT 0x80004005"):
        for frame in source.frames():
            got.append(frame)
    assert len(got) == 5
    assert lib.standin_live_objects() == live_before


def test_body_refresh_failing_on_the_first_frame_leaks_nothing(lib, tmp_path, monkeypatch, rng):
    frames_file = write_kinect20_frames(tmp_path / "f.txt", kinect20_scene(rng, 5))
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(frames_file))
    monkeypatch.setenv("KINECT20_STANDIN_FAIL", "GetAndRefreshBodyData:0")
    live_before = lib.standin_live_objects()
    with pytest.raises(DeviceError, match="IBodyFrame::GetAndRefreshBodyData failed"):
        kinect2.Kinect2Source(_args(lib)).open()
    assert _calls(lib).count("IBody::Release") == 6
    assert lib.standin_live_objects() == live_before


def test_missing_library_and_non_windows_without_a_library(tmp_path, monkeypatch):
    monkeypatch.delenv(kinect2.LIB_ENV, raising=False)
    with pytest.raises(DeviceError, match="no such file"):
        kinect2.Kinect2Source(argparse.Namespace(lib=str(tmp_path / "Kinect20.dll"))).open()
    if not kinect2._native.IS_WINDOWS:
        with pytest.raises(DeviceError, match="runs on Windows only"):
            kinect2.Kinect2Source(argparse.Namespace(lib=None)).open()


def test_library_without_the_entry_point_is_refused():
    import ctypes.util

    libm = ctypes.util.find_library("m")
    if libm is None:
        pytest.skip("no libm to stand for a wrong library")
    with pytest.raises(DeviceError, match="has no function GetDefaultKinectSensor"):
        kinect2._native.bind(ctypes.CDLL(libm), "GetDefaultKinectSensor", ctypes.c_int32, [], what=libm)


def test_through_the_real_reader_subprocess(standin, tmp_path, rng):
    scene = kinect20_scene(rng, limit=30)
    frames_file = write_kinect20_frames(tmp_path / "f.txt", scene)
    from tests.standins.build import run_reader

    messages, code, err = run_reader(["--source", "kinect2", "--lib", str(standin)],
                                     {"KINECT20_STANDIN_FRAMES": str(frames_file)}, until_frames=len(scene))
    assert code == 0, err
    hello = messages[0]
    assert hello["type"] == "hello" and hello["joint_set"] == "kinect_v2" and hello["source"] == "kinect2"
    frames = [m for m in messages if m["type"] == "frame"]
    assert [f["seq"] for f in frames] == list(range(len(scene)))
    assert [[b["id"] for b in f["bodies"]] for f in frames] == [[str(b["id"]) for b in s["bodies"]] for s in scene]
    assert frames[5]["bodies"][0]["p"][0] == pytest.approx(list(scene[5]["bodies"][0]["p"][0]), abs=1e-6)
    assert messages[-1]["type"] == "status" and messages[-1]["state"] == "stopped"


def test_reader_subprocess_reports_a_sensor_failure(standin, tmp_path, rng):
    from tests.standins.build import run_reader

    frames_file = write_kinect20_frames(tmp_path / "f.txt", kinect20_scene(rng, limit=3))
    messages, code, err = run_reader(["--source", "kinect2", "--lib", str(standin)],
                                     {"KINECT20_STANDIN_FRAMES": str(frames_file), "KINECT20_STANDIN_FAIL": "Open"},
                                     until_frames=1)
    assert code == 2, err
    errors = [m for m in messages if m["type"] == "error"]
    assert errors and "IKinectSensor::Open failed with HRESULT 0x80004005" in errors[0]["message"]
    assert "Traceback" not in err


def test_library_from_the_environment_variable(lib, tmp_path, monkeypatch, rng):
    frames_file = write_kinect20_frames(tmp_path / "f.txt", kinect20_scene(rng, 3))
    monkeypatch.setenv("KINECT20_STANDIN_FRAMES", str(frames_file))
    monkeypatch.setenv(kinect2.LIB_ENV, str(lib.so_path))
    source = kinect2.Kinect2Source(argparse.Namespace(lib=None, first_frame_timeout=2.0, poll_ms=1.0))
    header = source.open()
    assert header.sensor["library"] == str(lib.so_path)
    assert len(_collect(source, 3)) == 3
