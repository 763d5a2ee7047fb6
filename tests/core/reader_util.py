"""Helpers for the reader tests: synthetic takes, reader command lines, fake readers."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from kinect_retarget.core.skeleton import Body, Frame, Take, TakeHeader
from kinect_retarget.io.krec import write_krec
from tests.conftest import REPO


def make_take(path: Path, *, frames: int = 60, fps: float = 30.0, bodies=("7", "9"), seed: int = 3) -> Take:
    """A synthetic Kinect v2 take: each body sways around its own place, one joint inferred, one lost."""
    rng = np.random.default_rng(seed)
    base = {b: rng.normal(scale=0.3, size=(25, 3)) + [i - 0.5, 0.0, 2.5] for i, b in enumerate(bodies)}
    out = []
    for k in range(frames):
        t = k / fps
        frame_bodies = []
        for b in bodies:
            p = base[b] + 0.05 * np.sin(2 * np.pi * 0.5 * t + np.arange(25))[:, None]
            s = np.full(25, 2, dtype=np.int8)
            s[7] = 1
            s[21] = 0
            p[21] = np.nan
            frame_bodies.append(Body(id=b, positions=p, states=s))
        out.append(Frame(t=t, seq=k, bodies=frame_bodies))
    take = Take(TakeHeader(fps=fps, source="synthetic-test"), out)
    write_krec(path, take)
    return take


def reader_argv(*args: str) -> list[str]:
    return [sys.executable, "-m", "kinect_retarget.reader", *map(str, args)]


def reader_env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_reader(*args: str, **kwargs) -> subprocess.Popen:
    """The real reader as a raw subprocess (for exit-path tests that bypass the client)."""
    return subprocess.Popen(reader_argv(*args), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, env=reader_env(), cwd=REPO, **kwargs)


def fake_reader(tmp_path: Path, body: str) -> list[str]:
    """argv of a Python script standing in for the reader (``body`` is its code)."""
    script = tmp_path / "fake_reader.py"
    script.write_text("import json, sys, time\n"
                      "def out(obj):\n"
                      "    line = obj if isinstance(obj, str) else json.dumps(obj)\n"
                      "    sys.stdout.write(line + '\\n'); sys.stdout.flush()\n" + body)
    return [sys.executable, str(script)]


def hello(**over) -> dict:
    d = {"type": "hello", "protocol": 1, "joint_set": "kinect_v2", "fps": 30.0, "source": "fake",
         "space": "kinect_camera", "units": "m"}
    d.update(over)
    return d
