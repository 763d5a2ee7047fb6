"""Fuzzing every importer: empty, blank, binary, truncated, wrong column counts, NaN/inf, seeded byte flips.

Each case must end in a ``FormatError`` that names the file and the line (or,
for random flips that happen to keep the file valid, a normal read) — never a
bare traceback of another type and never a hang (the readers only move forward
through the input, so every case finishes in milliseconds).
"""

import json
import warnings
from dataclasses import dataclass
from typing import Callable

import numpy as np
import pytest

from kinect_retarget.errors import FormatError
from kinect_retarget.io import read_take
from kinect_retarget.io.generic_csv import read_generic_csv, write_generic_csv
from kinect_retarget.io.keraal import read_keraal_kinect, read_keraal_vicon
from kinect_retarget.io.krec import TruncatedTakeWarning, read_krec, write_krec
from kinect_retarget.io.labanotation import read_labanotation_csv
from kinect_retarget.io.msr_action3d import read_msr_action3d
from kinect_retarget.io.ntu import read_ntu, write_ntu
from tests.conftest import SAMPLES


def _head(path, lines: int) -> bytes:
    return b"".join(path.read_bytes().splitlines(keepends=True)[:lines])


def _small_take():
    take = read_ntu(SAMPLES / "ntu" / "synthetic_two_body.skeleton")
    take.frames = take.frames[:4]
    return take


def _ntu_sample(tmp_path) -> bytes:
    return write_ntu(tmp_path / "src.skeleton", _small_take()).read_bytes()


def _generic_sample(tmp_path) -> bytes:
    return write_generic_csv(tmp_path / "src.csv", _small_take()).read_bytes()


def _krec_sample(tmp_path) -> bytes:
    return write_krec(tmp_path / "src.krec", _small_take()).read_bytes()


@dataclass(frozen=True)
class Format:
    name: str
    suffix: str
    read: Callable
    sample: Callable  # tmp_path -> bytes of a small valid file
    separator: str | None  # token separator of data lines (None = whitespace); krec is handled apart
    data_line: int  # 1-based number of a data line to break


FORMATS = [
    Format("ntu", ".skeleton", read_ntu, _ntu_sample, None, 5),
    Format("labanotation", ".csv", read_labanotation_csv,
           lambda _: _head(SAMPLES / "labanotation" / "Ges01_wavehand.csv", 6), ",", 3),
    Format("keraal_kinect", ".txt", read_keraal_kinect,
           lambda _: _head(SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt", 6), None, 3),
    Format("keraal_vicon", ".txt", read_keraal_vicon,
           lambda _: _head(SAMPLES / "keraal" / "G3-Vicon-CTK-P1T1-Unknown-C-0.txt", 6), None, 3),
    Format("msr_action3d", ".txt", read_msr_action3d,
           lambda _: _head(SAMPLES / "msr_action3d" / "a01_s99_e01_skeleton3D.txt", 40), None, 3),
    Format("generic_csv", ".csv", read_generic_csv, _generic_sample, ",", 3),
    Format("krec", ".krec", read_krec, _krec_sample, None, 3),
]
IDS = [f.name for f in FORMATS]


def expect_error(fmt: Format, path, line: int | None = None) -> FormatError:
    with pytest.raises(FormatError) as err:
        fmt.read(path)
    assert err.value.path == str(path), err.value
    assert err.value.line is not None, err.value
    if line is not None:
        assert err.value.line == line, err.value
    return err.value


def write(tmp_path, fmt: Format, data: bytes, name="case"):
    path = tmp_path / f"{name}{fmt.suffix}"
    path.write_bytes(data)
    return path


def _lines(data: bytes) -> list[bytes]:
    return data.split(b"\n")


def _edit_token(fmt: Format, data: bytes, line: int, edit: Callable[[list[str]], list[str]]) -> bytes:
    """``data`` with the tokens of 1-based ``line`` passed through ``edit``."""
    lines = _lines(data)
    text = lines[line - 1].decode().rstrip("\r")
    end = "\r" if lines[line - 1].endswith(b"\r") else ""
    if fmt.separator is None:
        tokens = edit(text.split())
        lines[line - 1] = (" ".join(tokens) + end).encode()
    else:
        tokens = edit(text.split(fmt.separator))
        lines[line - 1] = (fmt.separator.join(tokens) + end).encode()
    return b"\n".join(lines)


def _edit_krec_joint(data: bytes, line: int, edit: Callable[[dict], str]) -> bytes:
    lines = _lines(data)
    frame = json.loads(lines[line - 1])
    lines[line - 1] = edit(frame).encode()
    return b"\n".join(lines)


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_the_small_samples_are_valid(tmp_path, fmt):
    fmt.read(write(tmp_path, fmt, fmt.sample(tmp_path)))


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_empty_and_blank_files(tmp_path, fmt):
    assert "empty file" in str(expect_error(fmt, write(tmp_path, fmt, b"", "empty"), line=1))
    expect_error(fmt, write(tmp_path, fmt, b"\n  \r\n\t\n", "blank"))


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_binary_garbage(tmp_path, fmt, rng):
    garbage = bytearray(rng.bytes(4000))
    garbage[100] = 0
    expect_error(fmt, write(tmp_path, fmt, bytes(garbage), "garbage"))
    latin1 = _lines(fmt.sample(tmp_path))
    latin1[1] = latin1[1][:5] + b"\xe9" + latin1[1][6:]
    expect_error(fmt, write(tmp_path, fmt, b"\n".join(latin1), "latin1"), line=2)


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_truncated_in_the_middle_of_a_line(tmp_path, fmt):
    data = fmt.sample(tmp_path)
    lines = data.split(b"\n")
    start = sum(len(x) + 1 for x in lines[: fmt.data_line - 1])
    cut = data[: start + len(lines[fmt.data_line - 1]) // 2]
    path = write(tmp_path, fmt, cut, "cut")
    if fmt.name == "krec":  # by design: the crash case, skipped with a warning
        with pytest.warns(TruncatedTakeWarning, match=rf":{fmt.data_line}: truncated last line"):
            take = read_krec(path)
        assert len(take.frames) == fmt.data_line - 2
    elif fmt.name == "ntu":
        # The joint line is short; a cut between frames would instead say "file ends early".
        assert "expected 12 values" in str(expect_error(fmt, path, line=fmt.data_line))
    else:
        expect_error(fmt, path, line=fmt.data_line)


def test_ntu_cut_between_records_says_the_file_ends_early(tmp_path):
    data = _ntu_sample(tmp_path)
    keep = b"".join(data.splitlines(keepends=True)[:40])
    path = tmp_path / "short.skeleton"
    path.write_bytes(keep)
    with pytest.raises(FormatError, match="file ends early") as err:
        read_ntu(path)
    assert err.value.line == 41


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_wrong_column_count(tmp_path, fmt):
    data = fmt.sample(tmp_path)
    for name, edit in (("short", lambda t: t[:-2]), ("long", lambda t: t + ["0.5", "0.5"])):
        if fmt.name == "krec":
            if name == "short":
                broken = _edit_krec_joint(data, fmt.data_line, lambda f: json.dumps(
                    {**f, "bodies": [{**f["bodies"][0], "p": f["bodies"][0]["p"][:-1]}]}))
            else:
                broken = _edit_krec_joint(data, fmt.data_line, lambda f: json.dumps(
                    {**f, "bodies": [{**f["bodies"][0], "s": f["bodies"][0]["s"] + [2]}]}))
        else:
            broken = _edit_token(fmt, data, fmt.data_line, edit)
        expect_error(fmt, write(tmp_path, fmt, broken, name), line=fmt.data_line)


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
@pytest.mark.parametrize("bad", ["nan", "inf", "-inf", "NaN"])
def test_nan_and_inf(tmp_path, fmt, bad):
    data = fmt.sample(tmp_path)
    if fmt.name == "krec":  # JSON's spellings of the non-finite (1e999 overflows to inf)
        literal = {"nan": "Infinity", "inf": "Infinity", "-inf": "-Infinity", "NaN": "1e999"}[bad]

        def edit(frame):
            frame["bodies"][0]["p"][0][0] = "__BAD__"
            return json.dumps(frame).replace('"__BAD__"', literal)

        broken = _edit_krec_joint(data, fmt.data_line, edit)
    else:
        column = 2 if fmt.name in ("labanotation", "keraal_kinect", "keraal_vicon") else 3  # a coordinate
        broken = _edit_token(fmt, data, fmt.data_line,
                             lambda t: t[:column - 1] + [bad] + t[column:])
    expect_error(fmt, write(tmp_path, fmt, broken, "nonfinite"), line=fmt.data_line)


def test_krec_nan_literal_reads_as_a_lost_joint(tmp_path):
    """JSON has no NaN; Python's parser accepts the literal, and the take reads it like null: not tracked."""
    data = _krec_sample(tmp_path)
    lines = data.split(b"\n")
    frame = json.loads(lines[2])
    frame["bodies"][0]["p"][0] = [float("nan")] * 3
    lines[2] = json.dumps(frame).encode()
    path = tmp_path / "nan.krec"
    path.write_bytes(b"\n".join(lines))
    body = read_krec(path).frames[1].bodies[0]
    assert np.isnan(body.positions[0]).all() and body.states[0] == 0


@pytest.mark.parametrize("fmt", FORMATS, ids=IDS)
def test_seeded_random_byte_flips(tmp_path, fmt):
    rng = np.random.default_rng(1234 + IDS.index(fmt.name))
    data = fmt.sample(tmp_path)
    outcomes = {"read": 0, "error": 0}
    for trial in range(40):
        mutated = bytearray(data)
        for _ in range(int(rng.integers(1, 4))):
            mutated[int(rng.integers(0, len(mutated)))] = int(rng.integers(0, 256))
        path = write(tmp_path, fmt, bytes(mutated), f"flip{trial}")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", TruncatedTakeWarning)
                fmt.read(path)
            outcomes["read"] += 1
        except FormatError as e:
            assert e.path == str(path) and e.line is not None, e
            outcomes["error"] += 1
    assert outcomes["error"] > 0, outcomes  # flips of 1-3 random bytes break most files


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f.name != "keraal_vicon"], ids=lambda f: f.name)
def test_read_take_reports_the_same_errors(tmp_path, fmt):
    """The dispatcher adds nothing between the user and a reader's FormatError."""
    data = fmt.sample(tmp_path)
    broken = data[: len(data) // 2] + b"\x00" + data[len(data) // 2:]
    path = write(tmp_path, fmt, broken, "dispatch")
    with pytest.raises(FormatError) as err:
        read_take(path)
    assert err.value.path == str(path) and err.value.line is not None
