"""``python -m kinect_retarget eval``: real subprocesses on real take files, tables and JSON."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.core.skeleton import Body, Frame, Take, TakeHeader
from kinect_retarget.io.krec import write_krec
from tests.conftest import REPO, SAMPLES
from tests.core.turning_bodies import sensed, turn_profile, turned

ROWS = {"raw_hips", "raw_shoulders", "paper", "paper_calibrated", "robust", "robust_no_still"}


def _cli(*args, timeout=300):
    return subprocess.run([sys.executable, "-m", "kinect_retarget", "eval", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def _toy_take(tmp_path, rng):
    t, yaw = turn_profile()
    p, st = sensed(turned(yaw), yaw, swap_deg=95.0, noise=0.004, rng=rng)
    header = TakeHeader(joint_set="kinect_v2", fps=30.0, source="test", space="blender_world",
                        swaps_when_back_facing=True)
    frames = [Frame(t=float(t[i]), seq=i, bodies=[Body(id="1", positions=p[i], states=st[i])]) for i in range(len(t))]
    take = tmp_path / "toy.krec"
    write_krec(take, Take(header, frames))
    truth = tmp_path / "toy_truth.npz"
    np.savez(truth, time=t, yaw_deg=yaw)
    return take, truth


def test_eval_turning_scores_a_take_against_its_truth(tmp_path, rng):
    take, truth = _toy_take(tmp_path, rng)
    out = tmp_path / "result.json"
    r = _cli("turning", take, "--truth", truth, "--json", out)
    assert r.returncode == 0, r.stderr
    assert "robust" in r.stdout and "median" in r.stdout
    data = json.loads(out.read_text())
    assert set(data["rows"]) == ROWS and data["offset_known"] is False
    robust = data["rows"]["robust"]
    assert robust["median"] < 5.0 and robust["flips"] == 0 and robust["responsive"]
    assert data["rows"]["raw_hips"]["p95"] > 90.0  # the sensor's labels, back-facing: wrong by 180°


def test_eval_turning_finds_the_simulator_truth_beside_the_take(tmp_path):
    from kinect_retarget.core import simulator
    from kinect_retarget.core.skeleton import Take as TakeType
    from kinect_retarget.io.bvh import bvh_to_take

    source = bvh_to_take(SAMPLES / "bvh" / "scaled_131_03.bvh")
    short = TakeType(source.header, source.frames[: len(source.frames) // 2])
    take, truth = simulator.simulate_take(short, camera_yaw_deg=45.0, seed=3, noise=False)
    path = tmp_path / "sim.krec"
    write_krec(path, take)
    simulator.write_truth(simulator.truth_path_for(path), truth)
    out = tmp_path / "sim.json"
    r = _cli("turning", path, "--json", out)
    assert r.returncode == 0, r.stderr
    data = json.loads(out.read_text())
    assert data["offset_known"] is True
    assert data["rows"]["robust"]["median"] < 10.0


def test_eval_without_truth_prints_a_summary(tmp_path, rng):
    take, _ = _toy_take(tmp_path, rng)
    r = _cli("turning", take)
    assert r.returncode == 0, r.stderr
    assert "no truth" in r.stdout and "region_changes" in r.stdout


def test_eval_all_writes_json_per_section(tmp_path):
    out = tmp_path / "eval"
    r = _cli("all", "--out", out, "--sections", "smoothing,still")
    assert r.returncode == 0, r.stderr
    assert "== smoothing" in r.stdout and "holt_default" in r.stdout
    summary = json.loads((out / "eval.json").read_text())
    assert set(summary) == {"smoothing", "still"}
    smoothing = json.loads((out / "smoothing.json").read_text())
    one = smoothing["Ges01_wavehand.csv"]
    assert one["one_euro"]["ratio"] < 0.5 and one["one_euro"]["lag_frames"] <= 1


def test_eval_list_and_bad_input_exit_2(tmp_path):
    r = _cli("list")
    assert r.returncode == 0
    for name in ("turning_sim", "turning_keraal", "still", "smoothing"):
        assert name in r.stdout
    missing = _cli("turning", tmp_path / "nope.krec")
    assert missing.returncode == 2 and missing.stderr.strip().count("\n") == 0 and "nope.krec" in missing.stderr
    bad_section = _cli("all", "--out", tmp_path / "x", "--sections", "magic")
    assert bad_section.returncode == 2 and "magic" in bad_section.stderr
    take = tmp_path / "t.krec"
    take.write_text('{"format":"krec","version":1,"joint_set":"kinect_v2","units":"m","space":"blender_world",'
                    '"fps":30,"source":"x"}\n', encoding="utf-8")
    bad_truth = tmp_path / "bad.npz"
    np.savez(bad_truth, nothing=np.zeros(3))
    r = _cli("turning", take, "--truth", bad_truth)
    assert r.returncode == 2, r.stderr


def test_sections_are_a_registry(tmp_path):
    from kinect_retarget.cli import eval as ev

    @ev.register_section("dummy_for_test", "a section another engineer might add")
    def dummy(ctx):
        return ev.SectionResult("dummy table", {"answer": 42})

    try:
        parser = __import__("kinect_retarget.cli", fromlist=["build_parser"]).build_parser()
        args = parser.parse_args(["eval", "all", "--out", str(tmp_path), "--sections", "dummy_for_test"])
        assert ev.run(args) == 0
        assert json.loads((tmp_path / "dummy_for_test.json").read_text())["answer"] == 42
    finally:
        ev.SECTIONS.pop("dummy_for_test", None)


def test_frames_before_the_first_body_are_not_scored(rng):
    """A take whose first frames hold no body: every row is scored from the first body on, alike."""
    from kinect_retarget.core.evaluation import turning_table
    from kinect_retarget.errors import ConfigError

    t, yaw = turn_profile()
    yaw = yaw - 90.0  # starts side-on: a placeholder 0° before the first body would be a 90° "flip"
    p, st = sensed(turned(yaw), yaw, swap_deg=95.0)
    p[:3], st[:3] = np.nan, 0
    table = turning_table(t, p, st, yaw, offset_deg=0.0, rows=("raw_hips", "robust"))
    assert all(r["unscored_start_frames"] == 3 for r in table.values())
    assert table["robust"]["flips"] == 0 and table["robust"]["median"] < 5.0
    p[:], st[:] = np.nan, 0
    with pytest.raises(ConfigError, match="never shows a usable body"):
        turning_table(t, p, st, yaw, offset_deg=0.0, rows=("robust",))


def _ar1(rng, n, sigma, rho):
    e = np.zeros(n)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal(0.0, sigma * np.sqrt(1.0 - rho * rho))
    return e


def test_a_kalman_filter_averages_white_noise_away_but_not_slow_correlated_noise(rng):
    from kinect_retarget.core.evaluation import track_yaw_ar1

    n = 600
    t = np.arange(n) / 30.0
    truth = 20.0 * np.sin(2 * np.pi * 0.2 * t)
    for rho, bound in ((0.0, 0.65), (0.95, None)):
        reading = truth + _ar1(rng, n, 2.0, rho)
        raw = np.median(np.abs(reading - truth))
        best = min(np.median(np.abs(track_yaw_ar1(t, reading, accel_psd=a, noise_deg=2.0, rho=rho) - truth))
                   for a in (1e1, 1e2, 1e3, 1e4))
        if bound is not None:
            assert best < bound * raw, (rho, best, raw)
        else:
            assert best > 0.85 * raw, (rho, best, raw)
        smoothed = track_yaw_ar1(t, reading, accel_psd=1e2, noise_deg=2.0, rho=rho, smooth=True)
        assert np.median(np.abs(smoothed - truth)) <= np.median(
            np.abs(track_yaw_ar1(t, reading, accel_psd=1e2, noise_deg=2.0, rho=rho) - truth)) + 1e-9


def test_the_yaw_tracker_predicts_through_gaps_and_unwraps():
    from kinect_retarget.core.evaluation import track_yaw_ar1
    from kinect_retarget.errors import ConfigError

    t = np.arange(200) / 30.0
    truth = 90.0 * t  # a steady turn through +180
    reading = (truth + 180.0) % 360.0 - 180.0
    reading[100:110] = np.nan
    out = track_yaw_ar1(t, reading, accel_psd=1e3, noise_deg=0.5, rho=0.0)
    assert np.isfinite(out).all()
    assert np.max(np.abs(np.diff(out))) < 10.0
    assert np.max(np.abs(out[20:] - truth[20:])) < 3.0
    with pytest.raises(ConfigError):
        track_yaw_ar1(t, reading, accel_psd=-1.0, noise_deg=1.0)


def test_the_hip_line_bound_section_runs_and_no_filter_of_the_line_beats_it_by_much(tmp_path):
    from kinect_retarget.cli.eval import EvalContext, SECTIONS

    res = SECTIONS["turning_bound"].run(EvalContext(out=tmp_path, seeds=(1,), camera_yaws=(0.0,)))
    assert res.skipped is None
    rows = res.data["rows"]
    assert set(rows) == {"raw_hips", "hip_line_true_labels", "knee_line_true_labels", "ankle_line_true_labels",
                         "shoulder_line_true_labels", "kalman_causal", "kalman_rts_noncausal"}
    assert rows["raw_hips"]["of_raw"] == pytest.approx(1.0)
    # the grid holds a near-identity filter, so the best filter is never much worse than the line it reads
    assert rows["kalman_causal"]["frames_median"] <= 1.05 * rows["hip_line_true_labels"]["frames_median"]
    # the truth is the pelvis: the hip line is its best witness, the legs and the chest turn on their own
    assert all(rows[f"{part}_line_true_labels"]["frames_median"] > 2 * rows["hip_line_true_labels"]["frames_median"]
               for part in ("knee", "ankle", "shoulder"))
    for name, r in rows.items():
        assert np.isfinite(r["frames_median"]) and name in res.text
