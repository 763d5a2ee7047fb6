"""SIGKILL mid-write: a real writer process is killed; every complete frame reads back and the take goes on."""

import os
import signal
import subprocess
import sys
import time
import warnings

import numpy as np
import pytest

from kinect_retarget.core.skeleton import Body, Frame, TakeHeader
from kinect_retarget.io.krec import KrecWriter, TruncatedTakeWarning, read_krec
from tests.conftest import REPO

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGKILL"), reason="needs POSIX SIGKILL")

MAX_FRAMES = 20000

WRITER = f"""
import sys
import numpy as np
from kinect_retarget.core.skeleton import Body, Frame, TakeHeader
from kinect_retarget.io.krec import KrecWriter

def frame(seq):
    p = seq + np.arange(75, dtype=float).reshape(25, 3) / 1000.0
    q = np.tile([1.0, 0.0, 0.0, 0.0], (25, 1))
    return Frame(t=seq / 30.0, seq=seq, bodies=[Body(id="7", positions=p, states=np.full(25, 2, np.int8),
                                                     orientations=q)])

with KrecWriter(sys.argv[1], TakeHeader(source="sigkill-test")) as w:
    for seq in range({MAX_FRAMES}):
        w.write(frame(seq))
        if seq == 50:
            print("ready", flush=True)
"""


def expected_positions(seq: int) -> np.ndarray:
    return seq + np.arange(75, dtype=float).reshape(25, 3) / 1000.0


def check_complete_frames(path) -> tuple[int, int]:
    """``(frames read, truncation warnings)``; asserts every frame is whole and in order."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        take = read_krec(path)
    truncated = [w for w in caught if issubclass(w.category, TruncatedTakeWarning)]
    seqs = [f.seq for f in take.frames]
    assert seqs == list(range(len(seqs))), "frames missing or out of order"
    for f in take.frames:
        np.testing.assert_array_equal(f.bodies[0].positions, expected_positions(f.seq))
        assert f.t == f.seq / 30.0
    return len(seqs), len(truncated)


@pytest.mark.parametrize("trial", range(3))
def test_sigkill_leaves_every_complete_frame_readable(tmp_path, rng, trial):
    path = tmp_path / f"killed{trial}.krec"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], stdout=subprocess.PIPE, env=env, cwd=REPO)
    try:
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(float(rng.uniform(0.0, 0.25)) * (trial + 1) / 3)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert proc.returncode == -signal.SIGKILL, "the writer finished before it could be killed"
    frames_before, _ = check_complete_frames(path)
    assert 51 <= frames_before < MAX_FRAMES

    # The take goes on after the crash: the recovered writer appends clean lines.
    with KrecWriter(path, TakeHeader(source="sigkill-test"), append=True) as w:
        for seq in range(frames_before, frames_before + 5):
            w.write(Frame(t=seq / 30.0, seq=seq, bodies=[Body(id="7", positions=expected_positions(seq),
                                                               states=np.full(25, 2, np.int8))]))
    assert check_complete_frames(path) == (frames_before + 5, 0)
