"""UI-PRMD pairs: conventions checked on the real takes, the pair found by name, bad files rejected in one line.

The Euler order, the frame and the units are not written in the files; the
real-data tests here would fail with any other choice: the feet must stay put
while a subject stands up from a chair, every bone keeps its length over a
take, the head is above the pelvis and the subject faces the sensor.
"""

import gzip
import itertools
import subprocess
import sys

import numpy as np
import pytest

from kinect_retarget.core.skeleton import INFERRED, J, TRACKED
from kinect_retarget.errors import FormatError
from kinect_retarget.io import read_take, sniff_format
from kinect_retarget.io.manifest import world_arrays
from kinect_retarget.io.uiprmd import (
    EULER_ORDER, _table, forward_kinematics, kinect_positions, pair_of, read_uiprmd,
)
from tests.conftest import REPO, SAMPLES, SHARED_DATA, needs_shared

SYNTH = SAMPLES / "ui_prmd"
SYNTH_POS = SYNTH / "synthetic_m00_s00_e01_positions.txt"
SYNTH_ANG = SYNTH / "synthetic_m00_s00_e01_angles.txt"
UIPRMD = SHARED_DATA / "ui_prmd"


def real(movement: str, subject: str, episode: str, kind: str = "positions", incorrect: bool = False):
    inc = "_inc" if incorrect else ""
    folder = {"positions": "kinect_pos", "angles": "kinect_ang"}[kind] + inc
    return UIPRMD / folder / f"{movement}_{subject}_{episode}_{kind}{inc}.txt.gz"


def copy_pair(tmp_path, pos: bytes, ang: bytes, stem="m00_s00_e01", gz=False):
    suffix = ".txt.gz" if gz else ".txt"
    p, a = tmp_path / f"{stem}_positions{suffix}", tmp_path / f"{stem}_angles{suffix}"
    p.write_bytes(gzip.compress(pos) if gz else pos)
    a.write_bytes(gzip.compress(ang) if gz else ang)
    return p, a


# ---------------------------------------------------------------- the synthetic pair


def test_synthetic_pair_reads_from_either_file_and_gzipped(tmp_path):
    a, b = read_take(SYNTH_POS), read_take(SYNTH_ANG)
    assert sniff_format(SYNTH_POS) == sniff_format(SYNTH_ANG) == "ui_prmd"
    ta, pa, sa = a.arrays()
    tb, pb, sb = b.arrays()
    assert pa.shape == (24, 25, 3) and a.header.fps == 30.0 and ta[-1] == pytest.approx(23 / 30)
    np.testing.assert_array_equal(pa, pb)
    assert a.header.meta["imported_from"] == SYNTH_POS.name and a.header.meta["angles_from"] == SYNTH_ANG.name
    p, _ = copy_pair(tmp_path, SYNTH_POS.read_bytes(), SYNTH_ANG.read_bytes(), gz=True)
    np.testing.assert_array_equal(read_take(p).arrays()[1], pa)
    hands = [J[f"{j}{s}"] for j in ("Hand", "HandTip", "Thumb") for s in ("Left", "Right")]
    assert (sa[:, hands] == INFERRED).all() and (np.delete(sa, hands, axis=1) == TRACKED).all()


def test_one_rotation_by_hand_fixes_axes_signs_and_units():
    offsets = np.zeros((1, 22, 3))
    offsets[0, 0] = [10.0, 100.0, -200.0]  # Waist, absolute cm
    offsets[0, 14] = [8.0, 0.0, 0.0]  # L-upper leg: 8 cm to the body's left
    offsets[0, 15] = [0.0, -40.0, 0.0]  # L-lower leg: 40 cm down
    angles = np.zeros((1, 22, 3))
    angles[0, 0, 1] = 90.0  # Waist turned +90 deg about the vertical: +x goes to -z
    angles[0, 14, 0] = 90.0  # the left hip about X by +90 deg: down (-y) goes to -z... turned with the waist
    joints = forward_kinematics(offsets, angles)
    np.testing.assert_allclose(joints[0, 14], [10.0, 100.0, -208.0], atol=1e-9)
    # R_waist (about y, 90) @ R_hip (about x, 90) @ (0, -40, 0): (0, 0, -40) -> (-40, 0, 0)
    np.testing.assert_allclose(joints[0, 15], [-30.0, 100.0, -208.0], atol=1e-9)
    positions, _ = kinect_positions(joints)
    np.testing.assert_allclose(positions[0, J["SpineBase"]], [-0.1, 1.0, 2.0])  # (-x, y, -z) / 100


# ---------------------------------------------------------------- bad input


def test_mismatched_pair_is_one_error(tmp_path):
    pos = SYNTH_POS.read_bytes()
    ang = b"".join(SYNTH_ANG.read_bytes().splitlines(keepends=True)[:20])
    p, _ = copy_pair(tmp_path, pos, ang)
    with pytest.raises(FormatError, match="mismatched pair: 24 frames of positions but 20 of angles") as err:
        read_take(p)
    assert err.value.line == 21


def test_missing_twin_says_which_file_it_looked_for(tmp_path):
    p = tmp_path / "m00_s00_e01_positions.txt"
    p.write_bytes(SYNTH_POS.read_bytes())
    with pytest.raises(FormatError, match="m00_s00_e01_angles.txt is in neither"):
        read_take(p)


def test_wrong_column_count_and_truncation_name_the_line(tmp_path):
    lines = SYNTH_ANG.read_bytes().splitlines(keepends=True)
    short = lines[:4] + [b",".join(lines[4].split(b",")[:-3]) + b"\n"] + lines[5:]
    p, _ = copy_pair(tmp_path, SYNTH_POS.read_bytes(), b"".join(short))
    with pytest.raises(FormatError, match="expected 66 comma-separated values .* got 63") as err:
        read_take(p)
    assert err.value.line == 5 and err.value.path.endswith("_angles.txt")
    rows = SYNTH_POS.read_bytes().splitlines(keepends=True)
    cut = b"".join(rows[:11]) + rows[11][: len(rows[11]) // 2]  # line 12 cut in the middle
    p, _ = copy_pair(tmp_path, cut, SYNTH_ANG.read_bytes(), stem="m00_s00_e02")
    with pytest.raises(FormatError, match="expected 66") as err:
        read_take(p)
    assert err.value.line == 12


def test_truncated_gzip_and_garbage(tmp_path):
    p, a = copy_pair(tmp_path, SYNTH_POS.read_bytes(), SYNTH_ANG.read_bytes(), gz=True)
    a.write_bytes(a.read_bytes()[:-30])
    with pytest.raises(FormatError, match="not a readable gzip file"):
        read_take(p)
    p, _ = copy_pair(tmp_path, SYNTH_POS.read_bytes().replace(b"0.000000", b"nan", 1), SYNTH_ANG.read_bytes(),
                     stem="m00_s00_e03")
    with pytest.raises(FormatError, match="NaN and infinity are not allowed") as err:
        read_take(p)
    assert err.value.line == 1
    p, _ = copy_pair(tmp_path, b"", SYNTH_ANG.read_bytes(), stem="m00_s00_e04")
    with pytest.raises(FormatError, match="empty file"):
        read_take(p)


@pytest.mark.parametrize("case", ["truncated", "mismatched", "columns"])
def test_score_and_convert_exit_2_with_one_line(tmp_path, case):
    pos, ang = SYNTH_POS.read_bytes(), SYNTH_ANG.read_bytes()
    if case == "mismatched":
        ang = b"".join(ang.splitlines(keepends=True)[:10])
    elif case == "columns":
        ang = ang.replace(b",", b" ", 5)
    p, a = copy_pair(tmp_path, pos, ang, gz=True)
    if case == "truncated":
        p.write_bytes(p.read_bytes()[:-50])
    for command in (["score", str(p), "--reference", str(SYNTH_ANG)], ["convert", str(p), str(tmp_path / "o.krec")]):
        result = subprocess.run([sys.executable, "-m", "kinect_retarget", *command], cwd=REPO, capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 2, result.stderr
        errors = [x for x in result.stderr.splitlines() if x.startswith("error:")]
        assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
        assert "m00_s00_e01_" in errors[0]
    assert not (tmp_path / "o.krec").exists()


# ---------------------------------------------------------------- the real takes


@needs_shared
def test_only_rz_rx_ry_keeps_the_feet_put_while_standing_up():
    """Sit to stand (m05), subjects 1-3: the hips rise 30-45 cm while the feet stay where they are."""
    for subject in ("s01", "s02", "s03"):
        offsets, angles = _table(real("m05", subject, "e01")), _table(real("m05", subject, "e01", "angles"))
        drift = {}
        for order in map("".join, itertools.permutations("xyz")):
            joints = forward_kinematics(offsets, angles, order)
            feet = joints[:, [16, 17, 20, 21]]  # ankles and toes
            drift[order] = float(np.ptp(feet, axis=0).max())
        rise = np.ptp(offsets[:, 0, 1])
        assert rise > 25.0  # cm: the Waist really moves
        assert drift[EULER_ORDER] < 20.0, drift
        assert all(drift[o] > 2.5 * drift[EULER_ORDER] for o in drift if o != EULER_ORDER), drift


@needs_shared
@pytest.mark.parametrize("movement", ["m02", "m05", "m06", "m07", "m10"])
def test_real_take_is_an_upright_body_facing_the_sensor(movement):
    take = read_take(real(movement, "s04", "e03", "angles", incorrect=True))
    assert take.header.meta["imported_from"] == f"{movement}_s04_e03_positions_inc.txt.gz"
    _, cam, _ = take.arrays()
    g = lambda n: cam[:, J[n]]
    # Kinect camera space: +y up, the body 1.5-4 m in front of the sensor, its left at smaller x.
    assert (g("Head")[:, 1] - g("SpineBase")[:, 1] > 0.45).all()
    assert (g("SpineBase")[:, 1] > np.maximum(g("AnkleLeft")[:, 1], g("AnkleRight")[:, 1])).all()
    assert 1.5 < np.median(g("SpineBase")[:, 2]) < 4.0
    assert np.median(g("ShoulderLeft")[:, 0] - g("ShoulderRight")[:, 0]) < -0.2
    assert np.median(g("FootLeft")[:, 2] - g("AnkleLeft")[:, 2]) < -0.02  # toes point at the sensor
    # Bone lengths stay put over the take (the sensor's own jitter: about a centimetre).
    for a, b in (("HipLeft", "KneeLeft"), ("KneeRight", "AnkleRight"), ("ShoulderLeft", "ElbowLeft"),
                 ("SpineBase", "SpineMid")):  # the forearm is the noisiest: 10 % on m10
        length = np.linalg.norm(g(a) - g(b), axis=-1)
        assert np.std(length) < 0.08 * np.median(length) and 0.15 < np.median(length) < 0.6, (a, b, np.std(length))
    # In Blender world (floor found from the feet), the body stands on the floor and faces -Y.
    _, world, _ = world_arrays(take)
    feet = world[:, [J["AnkleLeft"], J["AnkleRight"]], 2]
    assert np.median(feet.min(axis=1)) == pytest.approx(0.08, abs=0.08)
    trunk = world[:, J["SpineShoulder"]] - world[:, J["SpineBase"]]
    lean = np.degrees(np.arccos(trunk[:, 2] / np.linalg.norm(trunk, axis=-1)))
    assert np.percentile(lean, 10) < 15.0  # upright at times, even while a leg swings toward the sensor
    lateral = world[:, J["HipLeft"]] - world[:, J["HipRight"]]
    assert np.median(lateral[:, 0]) > 0.07  # the body's left is +X when it faces -Y


@needs_shared
def test_pair_is_found_in_the_sibling_folder():
    pos, ang = pair_of(real("m07", "s01", "e01", "angles"))
    assert pos == real("m07", "s01", "e01") and ang == real("m07", "s01", "e01", "angles")
    pos, ang = pair_of(real("m07", "s01", "e01", incorrect=True))
    assert ang == real("m07", "s01", "e01", "angles", incorrect=True)
    assert read_uiprmd(pos).header.source == "ui_prmd"
