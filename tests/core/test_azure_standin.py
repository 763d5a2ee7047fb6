"""The Azure Kinect / Femto source end to end against the compiled k4a + k4abt stand-in."""

from __future__ import annotations

import argparse
import ctypes

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinect_retarget.core.skeleton import canonical_from_joint_set
from kinect_retarget.errors import ConfigError, DeviceError
from kinect_retarget.reader.sources import azure
from tests.standins.build import azure_scene, compile_standin, standin_calls as _calls, write_k4a_frames
from tests.standins.build import collect_frames as _collect


@pytest.fixture(scope="module")
def standin(tmp_path_factory):
    return compile_standin("k4a_standin.c", tmp_path_factory.mktemp("k4a"))


@pytest.fixture
def lib(standin, tmp_path, monkeypatch):
    handle = ctypes.CDLL(str(standin))
    handle.standin_reset()
    handle.standin_live_objects.restype = ctypes.c_long
    log = tmp_path / "calls.log"
    monkeypatch.setenv("K4A_STANDIN_LOG", str(log))
    monkeypatch.delenv("K4A_STANDIN_FAIL", raising=False)
    handle.log_path, handle.so_path = log, standin
    return handle


def _args(lib, **kw):
    ns = argparse.Namespace(lib=str(lib.so_path), k4abt_lib=str(lib.so_path), device_index=0,
                            depth_mode="nfov_unbinned", processing_mode="cpu", gpu_device_id=0, model_path=None,
                            sensor_orientation="default", swap_when_back_facing=True, first_frame_timeout=1.0)
    for k, v in kw.items():
        setattr(ns, k, v)
    return ns


def test_struct_layouts_match_the_standin(lib):
    lib.standin_offsetof.restype = ctypes.c_long
    lib.standin_offsetof.argtypes = [ctypes.c_char_p, ctypes.c_char_p]
    structs = {
        "k4a_device_configuration_t": azure.K4aDeviceConfiguration, "k4a_calibration_t": azure.K4aCalibration,
        "k4a_calibration_camera_t": azure.K4aCalibrationCamera,
        "k4a_calibration_extrinsics_t": azure.K4aCalibrationExtrinsics,
        "k4a_calibration_intrinsics_t": azure.K4aCalibrationIntrinsics, "k4abt_joint_t": azure.K4abtJoint,
        "k4abt_skeleton_t": azure.K4abtSkeleton, "k4abt_tracker_configuration_t": azure.K4abtTrackerConfiguration,
    }
    for c_name, struct in structs.items():
        assert lib.standin_offsetof(c_name.encode(), b"sizeof") == ctypes.sizeof(struct), c_name
        for field, _ in struct._fields_:
            assert lib.standin_offsetof(c_name.encode(), field.encode()) == getattr(struct, field).offset, field


def test_real_take_comes_through_converted_to_kinect_camera_space(lib, tmp_path, monkeypatch, rng):
    scene = azure_scene(rng, limit=45)
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", scene)))
    live_before = lib.standin_live_objects()
    source = azure.AzureSource(_args(lib, depth_mode="wfov_2x2binned"))
    header = source.open()
    assert (header.joint_set, header.space, header.fps, header.swaps) == ("azure_kinect", "kinect_camera", 30.0, True)
    frames = _collect(source, len(scene))
    assert [f.seq for f in frames] == list(range(len(scene)))
    assert [f.t for f in frames] == pytest.approx([(s["usec"] - scene[0]["usec"]) / 1e6 for s in scene], abs=1e-9)
    for frame, want in zip(frames, scene):
        assert [b.id for b in frame.bodies] == [str(b["id"]) for b in want["bodies"]]
        got = frame.bodies[0]
        exp = want["bodies"][0]
        # back on the canonical body, the positions are the original Kinect v2 metres
        p, s = canonical_from_joint_set(got.positions, got.states, "azure_kinect")
        seen = exp["canonical_states"] > 0
        np.testing.assert_allclose(p[seen], exp["canonical"][seen], atol=1e-6)
        np.testing.assert_array_equal(s[seen], exp["canonical_states"][seen])
        assert got.states[0] == 2  # HIGH -> tracked
        assert np.isnan(got.positions[got.states == 0]).all()
        # orientations: the same joint frames, expressed in Kinect camera axes (180 deg about Z)
        flip = np.diag([-1.0, -1.0, 1.0])
        r_in = Rotation.from_quat(exp["q"], scalar_first=True).as_matrix()
        r_out = Rotation.from_quat(got.orientations, scalar_first=True).as_matrix()
        np.testing.assert_allclose(r_out, flip @ r_in, atol=1e-5)
    calls = _calls(lib)
    assert calls[:4] == ["k4a_device_get_installed_count", "k4a_device_open index=0",
                         "k4a_device_get_calibration depth_mode=3 color_resolution=0",
                         "k4a_device_start_cameras color_format=0 color_resolution=0 depth_mode=3 camera_fps=2 "
                         "synchronized_images_only=0 depth_delay_off_color_usec=0 wired_sync_mode=0 "
                         "subordinate_delay_off_master_usec=0 disable_streaming_indicator=0"]
    assert calls[4] == ("k4abt_tracker_create sensor_orientation=0 processing_mode=1 gpu_device_id=0 "
                        "model_path=(null) calibration.depth_mode=3 calibration.depth_width=640")
    assert calls.count("k4a_capture_release") == calls.count("k4abt_tracker_enqueue_capture timeout=200")
    assert calls.count("k4abt_frame_release") == len(scene)
    assert calls[-4:] == ["k4abt_tracker_shutdown", "k4abt_tracker_destroy", "k4a_device_stop_cameras",
                          "k4a_device_close"]
    assert lib.standin_live_objects() == live_before


def test_tracker_options_reach_the_sdk(lib, tmp_path, monkeypatch, rng):
    model = tmp_path / "dnn_model_2_0_lite_op11.onnx"
    model.write_bytes(b"onnx")
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", azure_scene(rng, 3))))
    source = azure.AzureSource(_args(lib, depth_mode="wfov_unbinned", processing_mode="tensorrt", gpu_device_id=3,
                                     model_path=str(model), sensor_orientation="flip180",
                                     swap_when_back_facing=False))
    header = source.open()
    source.close()
    assert header.fps == 15.0 and header.swaps is False
    with pytest.raises(DeviceError, match="no floor plane"):
        source.command("recalibrate_floor", {})
    assert source.stats() == {"frames": 0, "dropped_captures": 0}
    calls = _calls(lib)
    assert "camera_fps=1" in calls[3] and "depth_mode=4" in calls[3]
    assert calls[4].startswith(f"k4abt_tracker_create sensor_orientation=3 processing_mode=3 gpu_device_id=3 "
                               f"model_path={model} ")


def test_timeouts_are_waited_through(lib, tmp_path, monkeypatch, rng):
    scene = azure_scene(rng, 4)
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", scene)))
    monkeypatch.setenv("K4A_STANDIN_FAIL", "capture_timeout:3")
    source = azure.AzureSource(_args(lib))
    source.open()
    assert len(_collect(source, 4)) == 4


@pytest.mark.parametrize("fail, error, words", [
    ("count0", DeviceError, "no Azure Kinect or Orbbec Femto camera found"),
    ("open", DeviceError, "k4a_device_open(0) failed"),
    ("calibration", DeviceError, "k4a_device_get_calibration failed"),
    ("start_cameras", DeviceError, "k4a_device_start_cameras failed"),
    ("tracker_create", DeviceError, "--processing-mode cpu"),
])
def test_open_failures_are_clear_and_release_everything(lib, tmp_path, monkeypatch, rng, fail, error, words):
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", azure_scene(rng, 3))))
    monkeypatch.setenv("K4A_STANDIN_FAIL", fail)
    live_before = lib.standin_live_objects()
    with pytest.raises(error, match=words.replace("(", r"\(").replace(")", r"\)")):
        azure.AzureSource(_args(lib)).open()
    assert lib.standin_live_objects() == live_before
    assert "k4a_device_close" in _calls(lib) or fail in ("count0", "open")


@pytest.mark.parametrize("fail, words", [("capture_failed", "k4a_device_get_capture failed"),
                                         ("pop_failed", "k4abt_tracker_pop_result failed")])
def test_stream_failures_stop_with_a_device_error(lib, tmp_path, monkeypatch, rng, fail, words):
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", azure_scene(rng, 3))))
    live_before = lib.standin_live_objects()
    source = azure.AzureSource(_args(lib))
    source.open()
    monkeypatch.setenv("K4A_STANDIN_FAIL", fail)
    with pytest.raises(DeviceError, match=words):
        list(source.frames())
    assert lib.standin_live_objects() == live_before


def test_no_frames_at_all_is_a_timeout_error(lib, tmp_path, monkeypatch):
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", [])))
    source = azure.AzureSource(_args(lib, first_frame_timeout=0.3))
    source.open()
    with pytest.raises(DeviceError, match="sent no body frame within 0.3 s"):
        list(source.frames())


def test_bad_options_are_config_errors(lib, tmp_path):
    with pytest.raises(ConfigError, match="--model-path"):
        azure.AzureSource(_args(lib, model_path=str(tmp_path / "none.onnx")))
    with pytest.raises(ConfigError, match="--depth-mode"):
        azure.AzureSource(_args(lib, depth_mode="passive_ir"))


def test_orientation_formula_is_the_z_flip():
    q = Rotation.random(20, random_state=3).as_quat(scalar_first=True)
    out = azure.orientations_to_kinect_camera(q)
    np.testing.assert_allclose(Rotation.from_quat(out, scalar_first=True).as_matrix(),
                               np.diag([-1.0, -1.0, 1.0]) @ Rotation.from_quat(q, scalar_first=True).as_matrix(),
                               atol=1e-12)


def test_through_the_real_reader_subprocess(standin, tmp_path, rng):
    from tests.standins.build import run_reader

    scene = azure_scene(rng, limit=20)
    frames_file = write_k4a_frames(tmp_path / "f.txt", scene)
    messages, code, err = run_reader(
        ["--source", "azure", "--lib", str(standin), "--k4abt-lib", str(standin), "--processing-mode", "cpu"],
        {"K4A_STANDIN_FRAMES": str(frames_file)}, until_frames=len(scene))
    assert code == 0, err
    assert messages[0]["type"] == "hello" and messages[0]["joint_set"] == "azure_kinect"
    frames = [m for m in messages if m["type"] == "frame"]
    assert len(frames) == len(scene)
    pelvis_mm = scene[0]["bodies"][0]["p"][0]
    assert frames[0]["bodies"][0]["p"][0] == pytest.approx([-pelvis_mm[0] / 1000, -pelvis_mm[1] / 1000,
                                                            pelvis_mm[2] / 1000], abs=1e-6)


def test_close_from_another_thread_stops_a_waiting_stream(lib, tmp_path, monkeypatch, rng):
    import threading
    import time

    scene = azure_scene(rng, 5)
    monkeypatch.setenv("K4A_STANDIN_FRAMES", str(write_k4a_frames(tmp_path / "f.txt", scene)))
    live_before = lib.standin_live_objects()
    source = azure.AzureSource(_args(lib, first_frame_timeout=30.0))
    source.open()
    got, done = [], threading.Event()

    def consume():
        for frame in source.frames():
            got.append(frame)
        done.set()

    worker = threading.Thread(target=consume, daemon=True)
    worker.start()
    deadline = time.monotonic() + 60
    while len(got) < len(scene) and time.monotonic() < deadline:
        done.wait(0.01)
    source.close()  # the stream is now waiting on captures that never come
    assert done.wait(10.0), "frames() did not end after close()"  # a hang guard, not a speed check
    assert len(got) == len(scene)
    assert lib.standin_live_objects() == live_before


def _face_scene(rng, turns_deg, ear_confidence):
    """``azure_scene`` with the face joints placed on a head turned by each of ``turns_deg`` (degrees, to the
    performer's left) about the vertical, in k4abt's own axes (mm, +X right, +Y down, +Z forward)."""
    from kinect_retarget.core.skeleton import AZURE_KINECT

    scene = azure_scene(rng, limit=len(turns_deg))
    ix = {n: AZURE_KINECT.index(n) for n in ("HEAD", "NOSE", "EAR_LEFT", "EAR_RIGHT", "EYE_LEFT", "EYE_RIGHT")}
    for frame, turn, conf in zip(scene, turns_deg, ear_confidence):
        body = frame["bodies"][0]
        head = body["p"][ix["HEAD"]].copy()
        a = np.radians(turn)
        # Facing the sensor the left ear is at the sensor's image right (+X) and the nose toward it (−Z);
        # turning left (counter-clockwise seen from above, k4abt's +Y down) takes the left ear away (+Z).
        side = np.array([np.cos(a), 0.0, np.sin(a)])
        front = np.array([np.sin(a), 0.0, -np.cos(a)])
        p, c = body["p"].copy(), body["c"].copy()
        p[ix["EAR_LEFT"]], p[ix["EAR_RIGHT"]] = head + 75.0 * side, head - 75.0 * side
        p[ix["NOSE"]] = head + 95.0 * front + [0.0, 20.0, 0.0]
        p[ix["EYE_LEFT"]], p[ix["EYE_RIGHT"]] = head + 80 * front + 30 * side, head + 80 * front - 30 * side
        c[[ix["NOSE"], ix["EYE_LEFT"], ix["EYE_RIGHT"]]] = 2
        c[[ix["EAR_LEFT"], ix["EAR_RIGHT"]]] = conf
        body["p"], body["c"] = p, c
    return scene


def test_face_yaw_from_confident_face_joints_through_the_real_reader(standin, tmp_path, rng):
    from tests.standins.build import run_reader

    turns = [0.0, 40.0, -40.0, 75.0, 40.0, 40.0]
    conf = [2, 2, 2, 3, 1, 0]  # MEDIUM, MEDIUM, MEDIUM, HIGH, then LOW (predicted) and NONE: no face yaw
    frames_file = write_k4a_frames(tmp_path / "f.txt", _face_scene(rng, turns, conf))
    messages, code, err = run_reader(
        ["--source", "azure", "--lib", str(standin), "--k4abt-lib", str(standin), "--processing-mode", "cpu"],
        {"K4A_STANDIN_FRAMES": str(frames_file)}, until_frames=len(turns))
    assert code == 0, err
    frames = [m for m in messages if m["type"] == "frame"]
    got = [f["bodies"][0].get("face_yaw") for f in frames]
    assert got[:4] == pytest.approx(turns[:4], abs=1e-3)  # a head turned 40° left gives +40 (docs/DESIGN.md#yaw)
    assert got[4:] == [None, None]


def test_face_yaw_needs_the_nose_and_an_ear_span():
    p = np.zeros((32, 3))
    c = np.full(32, 2)
    p[azure.JOINT_EAR_LEFT], p[azure.JOINT_EAR_RIGHT] = [-0.075, 0.0, 2.0], [0.075, 0.0, 2.0]  # Kinect camera
    assert azure.face_yaw_deg(p, c) == pytest.approx(0.0)
    c[azure.JOINT_NOSE] = 1
    assert azure.face_yaw_deg(p, c) is None
    c[azure.JOINT_NOSE] = 2
    p[azure.JOINT_EAR_LEFT], p[azure.JOINT_EAR_RIGHT] = [0.0, 0.0, 2.02], [0.0, 0.0, 1.99]  # 3 cm: side-on fit
    assert azure.face_yaw_deg(p, c) is None
