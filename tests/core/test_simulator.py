"""Kinect simulator on the real CMU clips: raw yaw breaks side-on and back-facing; swaps, truth, seeds, noise."""

from __future__ import annotations

import numpy as np
import pytest

from kinect_retarget.core import simulator as sim
from kinect_retarget.core import coords
from kinect_retarget.core.coords import pose_from_floor
from kinect_retarget.core.skeleton import INFERRED, J, MIRROR, TRACKED, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import ConfigError, FormatError
from kinect_retarget.io.bvh import bvh_to_take
from kinect_retarget.io.krec import read_krec, write_krec
from tests.conftest import SAMPLES

HOP = SAMPLES / "bvh" / "scaled_131_03.bvh"
JACKS = SAMPLES / "bvh" / "CMU_13_29.bvh"


def _still_truth(pose_from: Take, seconds: float, fps: float = 120.0) -> Take:
    """A performer frozen in one real pose for ``seconds``: ground truth with no motion at all."""
    _, p, _ = pose_from.arrays()
    pose = p[0]  # standing, facing forward
    header = TakeHeader(joint_set="kinect_v2", fps=fps, source="still", space="blender_world",
                        swaps_when_back_facing=False)
    n = int(seconds * fps)
    st = np.full(25, TRACKED, dtype=np.int8)
    return Take(header, [Frame(t=i / fps, seq=i, bodies=[Body("0", pose.copy(), st.copy())]) for i in range(n)])


@pytest.fixture(scope="module")
def hop_truth():
    return bvh_to_take(HOP)


@pytest.fixture(scope="module")
def jacks_truth():
    return bvh_to_take(JACKS)


def world_of(take: Take) -> np.ndarray:
    """The simulated take's joints in the world its own floor plane defines, as any consumer would compute it."""
    _, p, _ = take.arrays()
    return pose_from_floor(take.header.floor).apply(p)


def raw_shoulder_error(take: Take, truth: dict) -> np.ndarray:
    w = world_of(take)
    raw = coords.line_yaw_deg(w[:, J["ShoulderLeft"]], w[:, J["ShoulderRight"]])
    return np.abs(coords.wrap_deg(raw - truth["chest_yaw_deg"] - sim.truth_yaw_offset(truth)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_raw_shoulder_yaw_breaks_side_on_and_back_facing_on_the_475_degree_hop(hop_truth, seed):
    take, truth = sim.simulate_take(hop_truth, seed=seed)
    yaw = truth["yaw_deg"]
    assert np.ptp(yaw) > 440  # the clip's ~475° of turning survives the resampling
    err = raw_shoulder_error(take, truth)
    view = np.abs(truth["view_deg"])
    ok = np.isfinite(err)
    facing, side, back = ok & (view < 30), ok & (view > 70) & (view < 110), ok & (view > 135)
    assert facing.sum() > 100 and side.sum() > 20 and back.sum() > 5
    assert np.median(err[facing]) < 3.0 and np.percentile(err[facing], 95) < 10.0
    assert np.median(err[side]) > 15.0
    assert np.median(err[back]) > 150.0  # labels swapped: the line points the other way


def test_swap_angle_is_drawn_per_seed_in_range(hop_truth):
    angles = [sim.simulate_take(hop_truth, seed=s, noise=False)[1]["swap_angle_deg"] for s in range(8)]
    assert all(70.0 <= a <= 110.0 for a in angles)
    assert len({round(a, 6) for a in angles}) == 8
    forced = sim.simulate_take(hop_truth, seed=3, noise=False, swap_angle_deg=100.0)[1]
    assert forced["swap_angle_deg"] == 100.0
    with pytest.raises(ConfigError):
        sim.simulate_take(hop_truth, swap_angle_deg=200.0)


@pytest.mark.parametrize("seed", [0, 5])
def test_swap_follows_the_view_angle_with_hysteresis(hop_truth, seed):
    take, truth = sim.simulate_take(hop_truth, seed=seed, noise=False)
    view, swapped, a = np.abs(truth["view_deg"]), truth["swapped"], truth["swap_angle_deg"]
    on = np.flatnonzero(swapped[1:] & ~swapped[:-1]) + 1
    off = np.flatnonzero(~swapped[1:] & swapped[:-1]) + 1
    assert len(on) >= 1 and len(off) >= 1
    assert (view[on] > a).all()
    assert (view[off] < a - sim.SWAP_HYSTERESIS_DEG).all()
    # Inside the hysteresis band the state holds: no frame is swapped with |view| below the band.
    assert not (swapped & (view < a - sim.SWAP_HYSTERESIS_DEG)).any()
    assert (swapped[view > max(a, 135.0)]).all()
    # Back to the camera and not collapsed (|view| > 135°): positions true, names mirrored.
    w = world_of(take)
    back = swapped & (view > 135)
    np.testing.assert_allclose(w[back], truth["joints"][back][:, MIRROR], atol=1e-9)


def test_truth_world_is_the_world_of_the_takes_own_floor_plane(hop_truth):
    take, truth = sim.simulate_take(hop_truth, seed=4, noise=False, camera_tilt_deg=12.0, camera_height=1.1)
    assert take.header.space == "kinect_camera" and take.header.swaps
    assert take.header.floor[3] == pytest.approx(1.1)
    assert sim.truth_yaw_offset(truth) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(truth["camera"], pose_from_floor(take.header.floor).as_matrix(), atol=1e-12)
    w = world_of(take)
    clean = (np.abs(truth["view_deg"]) < 40) & ~truth["swapped"]
    assert clean.sum() > 100
    np.testing.assert_allclose(w[clean], truth["joints"][clean], atol=1e-9)
    # Camera-space conventions of docs/DESIGN.md#coordinates: facing the sensor, ShoulderLeft.x < ShoulderRight.x; +Y up; +Z depth.
    _, p, _ = take.arrays()
    assert (p[clean, J["ShoulderLeft"], 0] < p[clean, J["ShoulderRight"], 0]).all()
    n = np.array(take.header.floor[:3])  # the camera is tilted: "up" is the floor normal
    assert ((p[clean, J["Head"]] - p[clean, J["SpineBase"]]) @ n > 0.3).all()
    # The performer stands about camera_distance away along the optical axis.
    assert np.median(np.linalg.norm(w[:, J["SpineBase"], :2], axis=1)) == pytest.approx(3.0, abs=0.4)
    # Feet on the floor of the truth world.
    assert np.percentile(truth["joints"][:, J["FootLeft"], 2], 5) == pytest.approx(0.0, abs=0.05)


def test_truth_yaw_is_the_true_hip_line_and_a_perfect_estimator_scores_zero(hop_truth):
    take, truth = sim.simulate_take(hop_truth, seed=1, camera_yaw_deg=45.0)
    j = truth["joints"]
    hips = coords.line_yaw_deg(j[:, J["HipLeft"]], j[:, J["HipRight"]])
    np.testing.assert_allclose(coords.wrap_deg(hips - truth["yaw_deg"] - sim.truth_yaw_offset(truth)), 0.0, atol=1e-9)
    assert np.abs(np.diff(truth["yaw_deg"])).max() < 60.0  # unwrapped: no ±360 jumps


def test_too_close_to_the_camera_the_legs_leave_the_view_and_are_inferred(hop_truth):
    still = _still_truth(hop_truth, 1.0)
    legs = [J[n] for n in ("AnkleLeft", "FootLeft", "AnkleRight", "FootRight")]
    near, _ = sim.simulate_take(still, noise=False, camera_distance=1.0, camera_height=1.0)
    st = near.arrays()[2]
    assert (st[:, legs] == INFERRED).all() and (st[:, J["SpineMid"]] == TRACKED).all()
    far, _ = sim.simulate_take(still, noise=False, camera_distance=3.0, camera_height=1.0)
    assert (far.arrays()[2] == TRACKED).all()


def test_camera_yaw_turns_the_performer_in_view(hop_truth, jacks_truth):
    _, front = sim.simulate_take(hop_truth, noise=False)
    _, side = sim.simulate_take(hop_truth, noise=False, camera_yaw_deg=90.0)
    assert abs(front["view_deg"][0]) < 15.0
    np.testing.assert_allclose(coords.wrap_deg(side["yaw_deg"] - front["yaw_deg"]), -90.0, atol=1e-6)
    # A performer who does not move: the camera 90° to their left sees them turned by -90°.
    still = _still_truth(jacks_truth, 2.0)
    _, front = sim.simulate_take(still, noise=False)
    _, side = sim.simulate_take(still, noise=False, camera_yaw_deg=90.0)
    np.testing.assert_allclose(coords.wrap_deg(side["view_deg"] - front["view_deg"]), -90.0, atol=1e-6)


def test_side_on_collapses_widths_and_infers_far_joints(hop_truth):
    take, truth = sim.simulate_take(hop_truth, seed=2)
    _, p, st = take.arrays()
    folded = np.degrees(np.arcsin(np.abs(np.sin(np.radians(truth["view_deg"])))))
    present = np.isfinite(p).all(axis=(1, 2))
    near_side_on, facing = present & (folded > 75), present & (folded < 30)
    # Shoulders, elbows, hips and knees stay in the field of view even when the hop comes close to the camera.
    body = [J[n] for n in ("ShoulderLeft", "ElbowLeft", "HipLeft", "KneeLeft",
                           "ShoulderRight", "ElbowRight", "HipRight", "KneeRight")]
    inferred = (st[:, body] == INFERRED).mean(axis=1)
    assert inferred[near_side_on].mean() > 0.15 > 0.02 > inferred[facing].mean()
    # Depth between the shoulders is squeezed against the truth's.
    cam_truth = (truth["joints"] - truth["camera"][:3, 3]) @ truth["camera"][:3, :3]
    true_dz = np.abs(cam_truth[:, J["ShoulderLeft"], 2] - cam_truth[:, J["ShoulderRight"], 2])
    seen_dz = np.abs(p[:, J["ShoulderLeft"], 2] - p[:, J["ShoulderRight"], 2])
    assert np.median(seen_dz[near_side_on] / true_dz[near_side_on]) < 0.6
    noise_free = sim.simulate_take(hop_truth, seed=2, noise=False)[0].arrays()[2]
    assert (noise_free[folded < 45][:, body] == TRACKED).all()


def test_determinism_per_seed(hop_truth):
    a, ta = sim.simulate_take(hop_truth, seed=11)
    b, tb = sim.simulate_take(hop_truth, seed=11)
    c, _ = sim.simulate_take(hop_truth, seed=12)
    pa, pb, pc = a.arrays()[1], b.arrays()[1], c.arrays()[1]
    np.testing.assert_array_equal(pa, pb)
    np.testing.assert_array_equal(a.arrays()[2], b.arrays()[2])
    for k in ("yaw_deg", "joints", "contacts", "swapped", "lost"):
        np.testing.assert_array_equal(ta[k], tb[k])
    both = np.isfinite(pa).all(axis=(1, 2)) & np.isfinite(pc).all(axis=(1, 2))
    assert np.abs(pa[both] - pc[both]).max() > 1e-3


def test_lost_frames_contacts_and_file_round_trip(tmp_path, jacks_truth):
    take, truth = sim.simulate_take(jacks_truth, seed=7)
    n = len(take.frames)
    assert n == len(truth["time"]) == truth["joints"].shape[0]
    assert truth["joints"].shape == (n, 25, 3) and truth["contacts"].shape == (n, 2)
    empty = np.array([not f.bodies for f in take.frames])
    np.testing.assert_array_equal(empty, truth["lost"])
    rate = sim.NOISE_MODEL["lost_enter"]
    assert 0.3 * rate * n <= empty.sum() <= 3.0 * rate * n + 3
    # Jumping jacks: both feet leave the floor at times, and both stand at others.
    c = truth["contacts"]
    assert (~c[:, 0] & ~c[:, 1]).mean() > 0.03 and (c[:, 0] & c[:, 1]).mean() > 0.3
    krec = write_krec(tmp_path / "jacks.krec", take)
    back = read_krec(krec)
    assert len(back.frames) == n and back.header.floor == pytest.approx(take.header.floor)
    np.testing.assert_allclose(back.arrays()[1], take.arrays()[1], atol=1e-12, equal_nan=True)
    tp = sim.write_truth(sim.truth_path_for(krec), truth)
    assert tp.name == "jacks.truth.npz"
    loaded = sim.read_truth(tp)
    for k in ("time", "yaw_deg", "joints", "contacts", "camera", "floor", "swapped", "lost"):
        np.testing.assert_array_equal(loaded[k], truth[k])
    assert loaded["swap_angle_deg"] == truth["swap_angle_deg"] and loaded["seed"] == 7
    assert sim.truth_yaw_offset(loaded) == pytest.approx(0.0, abs=1e-9)


def test_hop_contacts_show_single_leg_support(hop_truth):
    _, truth = sim.simulate_take(hop_truth, noise=False)
    c = truth["contacts"]
    assert (c[:, 0] ^ c[:, 1]).mean() > 0.2
    assert 0.2 < c.mean() < 0.95


def test_bad_truth_files_and_options(tmp_path, hop_truth):
    p = tmp_path / "x.truth.npz"
    p.write_bytes(b"not a zip at all")
    with pytest.raises(FormatError):
        sim.read_truth(p)
    np.savez(p, time=np.zeros(3))
    with pytest.raises(FormatError, match="lacks"):
        sim.read_truth(p)
    for bad in ({"camera_distance": 0.1}, {"camera_height": -1.0}, {"camera_yaw_deg": float("nan")},
                {"camera_tilt_deg": 80.0}, {"fps": 0.0}):
        with pytest.raises(ConfigError):
            sim.simulate_take(hop_truth, **bad)
    camera_take, _ = sim.simulate_take(hop_truth, noise=False)
    with pytest.raises(ConfigError, match="blender_world"):
        sim.simulate_take(camera_take)
    broken = Take(hop_truth.header, hop_truth.frames[:5] + [Frame(t=1.0, seq=5, bodies=[])])
    with pytest.raises(ConfigError, match="frame 5"):
        sim.simulate_take(broken)


def test_simulated_still_stretch_reproduces_the_fitted_noise(hop_truth):
    """Fit the noise model back from a simulated still performer: it must give the frozen parameters."""
    model = sim.NOISE_MODEL
    still = _still_truth(hop_truth, 240.0)
    take, truth = sim.simulate_take(still, seed=3, camera_distance=model["reference_depth_m"], camera_height=0.9)
    assert not truth["swapped"].any()
    refit = sim.fit_noise_model([take])
    sigma, rho = np.array(model["sigma_m"]), np.array(model["rho"])
    sigma2, rho2 = np.array(refit["sigma_m"]), np.array(refit["rho"])
    # The first differences (what jitter is made of) are pinned down well; sigma alone less so when rho is
    # near its 0.95 cap, where a small error in rho moves sigma = sd(diff) / sqrt(2 (1 - rho)) a lot.
    diff, diff2 = sigma * np.sqrt(2 * (1 - rho))[:, None], sigma2 * np.sqrt(2 * (1 - rho2))[:, None]
    assert 0.9 < np.median(diff2 / diff) < 1.1
    assert ((diff2 / diff > 0.75) & (diff2 / diff < 1.3)).all(), diff2 / diff
    assert np.median(np.abs(rho2 - rho)) < 0.05
    assert 0.75 < np.median(sigma2 / sigma) < 1.15
    # Jitter as docs/EVALUATION.md measures it (RMS of the second difference) per joint within 25 %.
    t, p, _ = take.arrays()
    ok = np.isfinite(p).all(axis=(1, 2))
    run = np.flatnonzero(ok[:-2] & ok[1:-1] & ok[2:])
    second = p[run + 2] - 2 * p[run + 1] + p[run]
    jitter = np.sqrt((second ** 2).mean(axis=0))  # (25, 3)
    # AR(1): Var(e_t - 2 e_{t-1} + e_{t-2}) = σ² (6 - 8ρ + 2ρ²).
    expected = sigma * np.sqrt(6 - 8 * rho + 2 * rho ** 2)[:, None]
    assert 0.8 < np.median(jitter / expected) < 1.2
