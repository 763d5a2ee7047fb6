"""`python -m kinect_retarget convert` as a real subprocess: exit 0 on good input, 2 and one error line on bad."""

import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.io import read_take
from kinect_retarget.io.generic_csv import read_generic_csv
from kinect_retarget.io.krec import read_krec
from kinect_retarget.io.ntu import read_ntu
from tests.conftest import REPO, SAMPLES


def convert(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", "kinect_retarget", "convert", *map(str, args)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def one_error_line(result) -> str:
    lines = [x for x in result.stderr.splitlines() if x.startswith("error:")]
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr, result.stderr
    return lines[0]


def test_labanotation_to_krec_equals_the_original(tmp_path):
    src = SAMPLES / "labanotation" / "KinectReader_Data_joints.csv"
    result = convert(src, tmp_path / "out.krec")
    assert result.returncode == 0, result.stderr
    assert "371 frames" in result.stderr and "done" in result.stderr  # progress on stderr, nothing on stdout
    assert result.stdout == ""
    original, back = read_take(src), read_krec(tmp_path / "out.krec")
    assert back.header == original.header
    for a, b in zip(original.arrays(), back.arrays()):
        np.testing.assert_array_equal(a, b)
    assert not list(tmp_path.glob("*.part"))


def test_ntu_one_body_by_id_and_by_index(tmp_path):
    src = SAMPLES / "ntu" / "synthetic_two_body.skeleton"
    by_id = convert(src, tmp_path / "id.krec", "--body", "72057594037931901")
    by_index = convert(src, tmp_path / "ix.krec", "--body", "1")
    assert by_id.returncode == 0 and by_index.returncode == 0, by_id.stderr + by_index.stderr
    a, b = read_krec(tmp_path / "id.krec"), read_krec(tmp_path / "ix.krec")
    assert a.body_ids == b.body_ids == ["72057594037931901"]
    assert len(a.frames) == 60 and sum(1 for f in a.frames if f.bodies) == 43  # absent 20-34 and 50-51


def test_keraal_to_csv_and_ntu_outputs(tmp_path):
    src = SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"
    assert convert(src, tmp_path / "k.csv").returncode == 0
    assert convert(src, tmp_path / "k.skeleton").returncode == 0
    original = read_take(src)
    np.testing.assert_array_equal(read_generic_csv(tmp_path / "k.csv").arrays()[1], original.arrays()[1])
    np.testing.assert_array_equal(read_ntu(tmp_path / "k.skeleton").arrays()[1], original.arrays()[1])


def test_bvh_simulated_writes_take_and_truth(tmp_path):
    pytest.importorskip("kinect_retarget.core.simulator", reason="engineer B's simulator is not in this checkout yet")
    out = tmp_path / "sim.krec"
    result = convert(SAMPLES / "bvh" / "scaled_131_03.bvh", out, "--simulate", "--camera-yaw", "30",
                     "--camera-distance", "3.5", "--camera-height", "1.0", "--seed", "7")
    assert result.returncode == 0, result.stderr
    take = read_krec(out)
    truth = np.load(tmp_path / "sim.truth.npz")
    assert len(take.frames) == len(truth["time"]) > 100
    assert float(truth["camera_yaw_deg"]) == 30.0 and int(truth["seed"]) == 7
    again = convert(SAMPLES / "bvh" / "scaled_131_03.bvh", tmp_path / "again.krec", "--simulate", "--camera-yaw", "30",
                    "--camera-distance", "3.5", "--camera-height", "1.0", "--seed", "7")
    assert again.returncode == 0
    assert (tmp_path / "again.krec").read_bytes() == out.read_bytes()  # seeded: the same take
    quiet = convert(SAMPLES / "bvh" / "scaled_131_03.bvh", tmp_path / "quiet.krec", "--simulate", "--no-noise")
    assert quiet.returncode == 0, quiet.stderr


def test_bvh_without_simulation(tmp_path):
    pytest.importorskip("kinect_retarget.io.bvh", reason="engineer B's BVH reader is not in this checkout yet")
    result = convert(SAMPLES / "bvh" / "131_03.bvh", tmp_path / "plain.krec")
    assert result.returncode == 0, result.stderr
    assert len(read_krec(tmp_path / "plain.krec").frames) > 100


@pytest.mark.parametrize("make_args, message", [
    (lambda d: [d / "missing.csv", d / "o.krec"], "does not exist"),
    (lambda d: [SAMPLES / "ntu" / "synthetic_two_body.skeleton", d / "o.fbx"], "must end in .krec"),
    (lambda d: [SAMPLES / "ntu" / "synthetic_two_body.skeleton", d / "nowhere" / "o.krec"], "does not exist"),
    (lambda d: [SAMPLES / "ntu" / "synthetic_two_body.skeleton", d / "o.krec", "--simulate"], "needs a .bvh input"),
    (lambda d: [SAMPLES / "ntu" / "synthetic_two_body.skeleton", d / "o.krec", "--seed", "3"],
     "--seed only make sense with --simulate"),
    (lambda d: [SAMPLES / "ntu" / "synthetic_two_body.skeleton", d / "o.krec", "--body", "5"],
     "--body 5: the take has no such body"),
    (lambda d: [SAMPLES / "keraal" / "G3-Vicon-ELK-P1T1-Unknown-C-0.txt", d / "o.krec"], "read_keraal_vicon"),
    (lambda d: [SAMPLES / "keraal" / "LICENSE", d / "o.krec"], "unknown take format"),
])
def test_bad_usage_exits_2_with_one_line(tmp_path, make_args, message):
    result = convert(*make_args(tmp_path))
    assert result.returncode == 2, result.stderr
    assert message in one_error_line(result)
    assert not (tmp_path / "o.krec").exists()


def test_malformed_input_exits_2_naming_file_and_line(tmp_path):
    lines = (SAMPLES / "labanotation" / "Ges01_wavehand.csv").read_text().splitlines()[:10]
    lines[6] = lines[6].replace(",2,", ",nan,", 1)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    result = convert(bad, tmp_path / "o.krec")
    assert result.returncode == 2
    assert f"{bad}:7: " in one_error_line(result) and "NaN" in one_error_line(result)
    assert not (tmp_path / "o.krec").exists()


def test_output_never_half_written_when_an_existing_output_is_replaced(tmp_path):
    out = tmp_path / "o.krec"
    assert convert(SAMPLES / "labanotation" / "Ges01_wavehand.csv", out).returncode == 0
    before = out.read_bytes()
    bad = tmp_path / "bad.skeleton"
    bad.write_bytes((SAMPLES / "ntu" / "synthetic_two_body.skeleton").read_bytes()[:5000])
    assert convert(bad, out).returncode == 2
    assert out.read_bytes() == before  # the failed conversion left the old take alone
