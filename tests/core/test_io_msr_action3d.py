"""MSR Action3D skeleton text: the synthetic sample, the joint order checked on the real files, bad files."""

import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.core.skeleton import J, KINECT_V1
from kinect_retarget.errors import FormatError
from kinect_retarget.io import read_take, sniff_format
from kinect_retarget.io.labanotation import read_labanotation_csv
from kinect_retarget.io.manifest import world_arrays
from kinect_retarget.io.msr_action3d import MSR_ORDER, read_msr_action3d
from tests.conftest import REPO, SAMPLES, SHARED_DATA, needs_shared

SYNTHETIC = SAMPLES / "msr_action3d" / "a01_s99_e01_skeleton3D.txt"
MSR = SHARED_DATA / "msr_action3d"


def test_synthetic_sample_reads_as_kinect_v1():
    assert sniff_format(SYNTHETIC) == "msr_action3d"
    take = read_take(SYNTHETIC)
    assert take.header.joint_set == "kinect_v1" and take.header.fps == 15.0
    assert take.header.space == "kinect_camera"
    assert len(take.frames) == 30 and take.frames[29].t == pytest.approx(29 / 15)
    assert [len(f.bodies) for f in take.frames[9:13]] == [1, 0, 0, 1]  # all-zero frames hold no body
    # Line 13 of the file is HandRight of frame 0, in MSR order; it lands on the v1 joint of that name.
    assert MSR_ORDER[12] == "HandRight"
    line = [float(v) for v in SYNTHETIC.read_text().splitlines()[12].split()]
    body = take.frames[0].bodies[0]
    np.testing.assert_allclose(body.positions[KINECT_V1.index("HandRight")], line[:3])
    # The sample was made from Ges01 (every second frame): the same joints come back on the canonical body.
    source = read_labanotation_csv(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    _t, p, s = take.arrays()
    _t2, q, _s2 = source.arrays()
    for name in ("Head", "HandRight", "FootLeft", "ShoulderLeft", "SpineBase"):
        np.testing.assert_allclose(p[0, J[name]], q[0, J[name]], atol=1e-6)
        np.testing.assert_allclose(p[4, J[name]], q[8, J[name]], atol=1e-6)
    # Confidence 0 (as the real spine and foot lines have) is inferred, not lost; Neck is not in v1.
    assert s[0, J["SpineBase"]] == 1 and s[0, J["HandRight"]] == 2 and s[0, J["Neck"]] == 0


def _write(tmp_path, name, text):
    path = tmp_path / name
    path.write_text(text)
    return path


@pytest.mark.parametrize("case", ["lines", "nan", "empty", "columns"])
def test_malformed_files_are_one_line_and_exit_2(tmp_path, case):
    good = SYNTHETIC.read_text().splitlines()
    text = {"lines": "\n".join(good[:39]) + "\n",  # one joint line short of two frames
            "nan": "\n".join(good[:5] + ["0.1 nan 2.5 1.0"] + good[6:40]) + "\n",
            "empty": "",
            "columns": "\n".join(good[:5] + ["0.1 0.2 2.5"] + good[6:40]) + "\n"}[case]
    path = _write(tmp_path, "a01_s01_e01_skeleton3D.txt", text)
    with pytest.raises(FormatError) as err:
        read_msr_action3d(path)
    assert err.value.line is not None
    expected = {"lines": "not a whole number of 20-joint frames", "nan": "NaN", "empty": "empty file",
                "columns": "expected 4 values"}[case]
    assert expected in str(err.value)
    manifest = _write(tmp_path, "m.json", f'[{{"file": "{path.name}", "label": "wave", "subject": "s01"}}, '
                                          f'{{"file": "{SYNTHETIC}", "label": "other", "subject": "s02"}}]')
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "classify", "train", "--data", str(manifest),
                        "--out", str(tmp_path / "m.npz")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and path.name in r.stderr, r.stderr
    assert not (tmp_path / "m.npz").exists()


# ---------------------------------------------------------------- the real files (../shared)

def _real_files():
    return sorted(MSR.glob("a*_s*_e*_skeleton3D.txt"))


def _bone_spread(p: np.ndarray) -> float:
    """Median over bones of (std / median) of the bone's length over a take ``p (F, 20, 3)`` in v1 order."""
    out = []
    for j, parent in enumerate(KINECT_V1.parents):
        if parent < 0:
            continue
        length = np.linalg.norm(p[:, j] - p[:, parent], axis=-1)
        length = length[np.isfinite(length)]
        out.append(np.std(length) / max(np.median(length), 1e-6))
    return float(np.median(out))


@needs_shared
def test_real_joint_order_keeps_bones_rigid():
    """Bone lengths stay constant over a take in MSR_ORDER; a wrong order (elbow/wrist or knee/ankle swapped) does not."""
    files = _real_files()
    assert len(files) > 250
    ours, swapped = [], []
    elbow, wrist = KINECT_V1.index("ElbowRight"), KINECT_V1.index("WristRight")
    knee, ankle = KINECT_V1.index("KneeLeft"), KINECT_V1.index("AnkleLeft")
    for f in files[::7]:
        take = read_msr_action3d(f)
        if not take.body_ids:
            continue
        _t, p, _s = take.arrays(canonical=False)
        ours.append(_bone_spread(p))
        wrong = p.copy()
        wrong[:, [elbow, wrist]] = wrong[:, [wrist, elbow]]
        wrong[:, [knee, ankle]] = wrong[:, [ankle, knee]]
        swapped.append(_bone_spread(wrong))
    assert np.median(ours) < 0.08
    assert np.median(swapped) > 1.5 * np.median(ours)


@needs_shared
def test_real_head_highest_feet_lowest_left_at_left():
    """Standing (first frame of every take, in the world frame): head on top, feet at the bottom, left on the left."""
    heads, feet, sides, count = 0, 0, 0, 0
    for f in _real_files():
        take = read_take(f)
        if not take.body_ids:
            continue
        _t, p, _s = world_arrays(take)
        ok = np.where(np.isfinite(p[:, J["SpineBase"]]).all(-1))[0]
        frame = p[ok[0]]
        z = {name: frame[J[name], 2] for name in ("SpineBase", "SpineMid", "SpineShoulder", "Head", "ShoulderLeft",
                                                    "ShoulderRight", "ElbowLeft", "ElbowRight", "HipLeft",
                                                    "HipRight", "KneeLeft", "KneeRight", "AnkleLeft",
                                                    "AnkleRight", "FootLeft", "FootRight")}
        count += 1
        heads += max(z, key=z.get) == "Head"
        feet += set(sorted(z, key=z.get)[:2]) <= {"FootLeft", "FootRight", "AnkleLeft", "AnkleRight"}
        # Facing the sensor is facing −Y in the world: the performer's left shoulder is at +X.
        sides += frame[J["ShoulderLeft"], 0] > frame[J["ShoulderRight"], 0]
    assert count > 250
    assert heads / count > 0.95 and feet / count > 0.95 and sides / count > 0.95


@needs_shared
def test_real_right_side_is_the_one_that_acts():
    """The performers did one-arm and one-leg actions with the right side: that hand and foot move most."""
    hand, foot, forward = [], [], []
    for f in _real_files():
        action = f.name[:3]
        if action not in ("a01", "a14"):
            continue
        _t, p, _s = read_msr_action3d(f).arrays()
        travel = np.nansum(np.linalg.norm(np.diff(p, axis=0), axis=-1), axis=0)
        if action == "a01":
            hand.append(travel[J["HandRight"]] > travel[J["HandLeft"]])
        else:
            foot.append(travel[J["FootRight"]] > travel[J["FootLeft"]])
            # A forward kick goes toward the sensor: the kicking foot's depth (camera z) gets smaller.
            depth = p[:, J["FootRight"], 2]
            forward.append(np.nanmin(depth) < np.nanmedian(depth[:3]) - 0.1)
    assert np.mean(hand) > 0.9 and np.mean(foot) > 0.9 and np.mean(forward) > 0.9
