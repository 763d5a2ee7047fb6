"""``io.read_take`` picks the right reader by extension and by sniffing shared extensions; ``FORMATS`` lists them."""

import shutil

import pytest

from kinect_retarget.errors import ConfigError, FormatError
from kinect_retarget.io import FORMATS, read_take, sniff_format
from kinect_retarget.io.generic_csv import write_generic_csv
from kinect_retarget.io.krec import write_krec
from tests.conftest import SAMPLES

CASES = [
    (SAMPLES / "labanotation" / "Ges03_drawlines.csv", "labanotation", 213),
    (SAMPLES / "ntu" / "synthetic_two_body.skeleton", "ntu", 60),
    (SAMPLES / "keraal" / "G3-Kinect-RTK-P1T1-Unknown-C-0.txt", "keraal_kinect", 193),
    (SAMPLES / "generic" / "two_bodies.csv", "generic_csv", 6),
]


@pytest.mark.parametrize("path, key, frames", CASES, ids=[c[1] for c in CASES])
def test_sniff_and_read(path, key, frames):
    assert sniff_format(path) == key
    take = read_take(path)
    assert len(take.frames) == frames and take.header.joint_set == "kinect_v2"


def test_generic_csv_and_krec_are_recognised(tmp_path):
    take = read_take(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    csv = write_generic_csv(tmp_path / "g.csv", take)
    assert sniff_format(csv) == "generic_csv" and len(read_take(csv).frames) == 154
    krec = write_krec(tmp_path / "k.krec", take)
    assert sniff_format(krec) == "krec" and len(read_take(krec).frames) == 154
    renamed = shutil.copy(krec, tmp_path / "k.take")  # content tells even under another name
    assert sniff_format(renamed) == "krec"


def test_bvh_goes_to_the_bvh_module():
    path = SAMPLES / "bvh" / "scaled_131_03.bvh"
    assert sniff_format(path) == "bvh"
    pytest.importorskip("kinect_retarget.io.bvh", reason="engineer B's BVH reader is not in this checkout yet")
    take = read_take(path)
    assert len(take.frames) == 1248  # "Frames: 1248" in its MOTION header


def test_vicon_is_refused_with_a_pointer_to_its_reader():
    with pytest.raises(FormatError, match="read_keraal_vicon"):
        read_take(SAMPLES / "keraal" / "G3-Vicon-CTK-P1T1-Unknown-C-0.txt")


def test_options_reach_the_reader():
    take = read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton", fps=15.0)
    assert take.header.fps == 15.0 and take.frames[1].t == pytest.approx(1 / 15)
    take = read_take(SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt", format="keraal_kinect", fps=10.0)
    assert take.frames[1].t == pytest.approx(0.1)


def test_unknown_things_are_clear_errors(tmp_path):
    odd = tmp_path / "take.xyz"
    odd.write_text("hello\n")
    with pytest.raises(FormatError, match=r"unknown take format '\.xyz'; readable: \.bvh, \.csv"):
        read_take(odd)
    csv = tmp_path / "other.csv"
    csv.write_text("a;b;c\n1;2;3\n")
    with pytest.raises(FormatError, match="neither the Labanotation layout"):
        read_take(csv)
    txt = tmp_path / "other.txt"
    txt.write_text("1 2 3\n")
    with pytest.raises(FormatError, match="this one has 3"):
        read_take(txt)
    with pytest.raises(ConfigError, match="unknown format 'fbx'"):
        read_take(csv, format="fbx")
    with pytest.raises(FileNotFoundError):
        read_take(tmp_path / "missing.krec")


def test_formats_table_is_complete():
    assert set(FORMATS) == {"krec", "ntu", "labanotation", "generic_csv", "keraal_kinect", "keraal_vicon", "bvh",
                            "msr_action3d", "ui_prmd"}
    assert all(f.extensions and f.description for f in FORMATS.values())


@pytest.mark.parametrize("fps", [0, -30, float("nan"), float("inf"), "fast"])
def test_a_bad_frame_rate_option_is_a_config_error(fps):
    with pytest.raises(ConfigError, match="fps must be a positive number"):
        read_take(SAMPLES / "ntu" / "synthetic_two_body.skeleton", fps=fps)
    with pytest.raises(ConfigError, match="fps must be a positive number"):
        read_take(SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt", fps=fps)
