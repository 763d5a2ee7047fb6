"""``python -m kinect_retarget record``: a replayed take recorded back through the real reader."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from kinect_retarget.io.krec import read_krec
from tests.conftest import REPO
from tests.core.reader_util import make_take, reader_env


def record(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "kinect_retarget", "record", *map(str, args)], cwd=REPO,
                          env=reader_env(), capture_output=True, text=True, timeout=timeout)


def test_record_a_replay_to_krec(tmp_path):
    take = make_take(tmp_path / "in.krec", frames=24)
    out = record("--out", tmp_path / "out.krec", "--", "--source", "replay", "--input", tmp_path / "in.krec",
                 "--speed", "4")
    assert out.returncode == 0, out.stderr
    assert "recorded 24 frames" in out.stderr
    got = read_krec(tmp_path / "out.krec")
    assert got.header.source == "synthetic-test" and len(got.frames) == 24
    for a, b in zip(got.frames, take.frames):
        assert a.seq == b.seq
        np.testing.assert_allclose(a.bodies[1].positions, b.bodies[1].positions, equal_nan=True)


def test_record_stops_after_n_frames_and_refuses_to_overwrite(tmp_path):
    make_take(tmp_path / "in.krec", frames=30)
    args = ["--", "--source", "replay", "--input", tmp_path / "in.krec", "--loop", "--speed", "4"]
    out = record("--out", tmp_path / "out.krec", "--frames", "10", *args)
    assert out.returncode == 0, out.stderr
    assert [f.seq for f in read_krec(tmp_path / "out.krec").frames] == list(range(10))
    again = record("--out", tmp_path / "out.krec", "--frames", "10", *args)
    assert again.returncode == 2 and "exists; pass --overwrite" in again.stderr


def test_record_reports_a_reader_that_cannot_start(tmp_path):
    out = record("--out", tmp_path / "out.krec", "--", "--source", "replay", "--input", tmp_path / "none.krec")
    assert out.returncode == 2
    assert "none.krec: no such take file" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "out.krec").exists()
