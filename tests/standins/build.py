"""Compiling the C stand-ins and writing their frame files from a real recorded take (test helpers)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

HERE = Path(__file__).resolve().parent
LABANOTATION_SAMPLE = HERE.parents[1] / "samples" / "labanotation" / "Ges01_wavehand.csv"

# Tracking ids above 2**53, as the Kinect v2 gives them: they must survive as exact strings.
BODY_IDS = (72057594037931101, 72057594037931245)


def compile_standin(source: str, out_dir: Path) -> Path:
    """``gcc -shared`` the stand-in ``source`` (a file in tests/standins) into ``out_dir``; skip without gcc."""
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("gcc is not installed: the SDK stand-ins cannot be built")
    out = out_dir / (Path(source).stem + ".so")
    cmd = [gcc, "-std=c11", "-Wall", "-Wextra", "-Wno-unused-parameter",
           "-O1", "-shared", "-fPIC", "-o", str(out), str(HERE / source)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"gcc failed on {source}:\n{done.stderr}"
    return out


def labanotation_frames(path: Path = LABANOTATION_SAMPLE, limit: int | None = None):
    """``(ticks (F,) int64 in 100 ns, positions (F, 25, 3) m, states (F, 25))`` of a real Kinect v2 CSV.

    The Microsoft Labanotation Suite's layout: RelativeTime ticks, then 25 × (x, y, z, state).
    """
    if not path.is_file():
        pytest.skip(f"{path} is missing (samples/ not in this checkout)")
    ticks, rows = [], []
    for line in path.read_text().splitlines():
        cells = [c for c in line.strip().split(",") if c != ""]
        if len(cells) < 101:
            continue
        ticks.append(int(cells[0]))
        rows.append([float(c) for c in cells[1:101]])
        if limit is not None and len(rows) >= limit:
            break
    arr = np.asarray(rows).reshape(-1, 25, 4)
    return np.asarray(ticks, dtype=np.int64), arr[..., :3], arr[..., 3].astype(np.int8)


def unit_quaternions(rng, shape) -> np.ndarray:
    """Random unit quaternions ``shape + (4,)`` (w, x, y, z), w >= 0."""
    q = rng.normal(size=tuple(shape) + (4,))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return q * np.sign(q[..., :1] + 1e-12)


def kinect20_scene(rng, limit: int = 60):
    """Two performers from the real take: body 0 all along in slot 1, body 1 (shifted 0.8 m) in slot 4 for the
    middle third only (it appears and vanishes). Returns a list of frame dicts the writers understand."""
    ticks, pos, st = labanotation_frames(limit=limit)
    q = unit_quaternions(rng, pos.shape[:2])
    q[:, [3, 15, 19, 21, 22, 23, 24]] = 0.0  # leaf joints: the SDK reports zero orientations there
    frames = []
    n = len(ticks)
    for i in range(n):
        bodies = [dict(slot=1, id=BODY_IDS[0], hands=(2 + i % 3, 3), clipped=i % 16, p=pos[i], s=st[i], q=q[i])]
        if n // 3 <= i < 2 * n // 3:
            shifted = pos[i] + np.array([0.8, 0.0, 0.3])
            bodies.append(dict(slot=4, id=BODY_IDS[1], hands=(4, 1), clipped=0, p=shifted, s=st[i], q=q[i, ::-1]))
        frames.append(dict(ticks=int(ticks[i]), floor=(0.0, 0.9848, -0.1736, 0.81), bodies=bodies))
    return frames


def write_kinect20_frames(path: Path, frames) -> Path:
    """The Kinect20 stand-in's frame file (format in kinect20_standin.c); quaternions given w, x, y, z."""
    lines = ["kinect20-standin 1", str(len(frames))]
    for f in frames:
        lines.append("F %d %.7g %.7g %.7g %.7g %d" % ((f["ticks"],) + tuple(f["floor"]) + (len(f["bodies"]),)))
        for b in f["bodies"]:
            lines.append("B %d %d %d %d %d" % (b["slot"], b["id"], b["hands"][0], b["hands"][1], b["clipped"]))
            for p, s, q in zip(b["p"], b["s"], b["q"]):
                # the SDK's Vector4 order is x, y, z, w
                lines.append("%.7g %.7g %.7g %d %.7g %.7g %.7g %.7g" % (p[0], p[1], p[2], s, q[1], q[2], q[3], q[0]))
    path.write_text("\n".join(lines) + "\n")
    return path


def azure_scene(rng, limit: int = 45):
    """The real take as k4abt would report it: 32 joints, mm, +Y down, orientations w, x, y, z, confidences.

    Joints k4abt has and Kinect v2 lacks (clavicles, nose, eyes, ears) get confidence NONE.
    Body ids are small integers (k4abt's uint32 ids). Returns frame dicts with ``usec`` and ``bodies``.
    """
    from kinect_retarget.core.skeleton import _TO_CANONICAL, AZURE_KINECT, J

    ticks, pos, st = labanotation_frames(limit=limit)
    to_canonical = {src: canon for canon, src in _TO_CANONICAL["azure_kinect"].items()}
    frames = []
    for i in range(len(ticks)):
        p_mm = np.zeros((32, 3))
        conf = np.zeros(32, dtype=int)
        for a, name in enumerate(AZURE_KINECT.joints):
            canon = to_canonical.get(name)
            source = J[canon] if canon else J["Head"]
            p_mm[a] = pos[i, source] * np.array([-1.0, -1.0, 1.0]) * 1000.0
            conf[a] = {0: 0, 1: 1, 2: 2}[int(st[i, source])] if canon else 0
        conf[AZURE_KINECT.index("PELVIS")] = 3  # HIGH appears too (maps to tracked)
        q = unit_quaternions(rng, (32,))
        bodies = [dict(id=1, p=p_mm, q=q, c=conf, canonical=pos[i], canonical_states=st[i])]
        if i % 2:
            bodies.append(dict(id=7, p=p_mm + [500.0, 0, 200.0], q=q, c=conf, canonical=None, canonical_states=None))
        frames.append(dict(usec=5_000_000 + (int(ticks[i]) - int(ticks[0])) // 10, bodies=bodies))
    return frames


def write_k4a_frames(path: Path, frames) -> Path:
    """The k4a stand-in's frame file (format in k4a_standin.c)."""
    lines = [f"k4a-standin 1 {len(frames)}"]
    for f in frames:
        lines.append(f"F {f['usec']} {len(f['bodies'])}")
        for b in f["bodies"]:
            lines.append(f"B {b['id']}")
            for p, q, c in zip(b["p"], b["q"], b["c"]):
                lines.append("%.9g %.9g %.9g %.9g %.9g %.9g %.9g %d" % (tuple(p) + tuple(q) + (c,)))
    path.write_text("\n".join(lines) + "\n")
    return path


def kinect10_scene(limit: int = 40):
    """The real take as the Kinect SDK 1.8 reports it: 20 joints in skeleton space, tracking id, one performer
    in slot 2 (TRACKED) and, every third frame, a POSITION_ONLY skeleton in slot 5 that carries no joints."""
    from kinect_retarget.core.skeleton import KINECT_V1, J

    v1_to_v2 = {"HipCenter": "SpineBase", "Spine": "SpineMid", "ShoulderCenter": "SpineShoulder"}
    ticks, pos, st = labanotation_frames(limit=limit)
    index = [J[v1_to_v2.get(name, name)] for name in KINECT_V1.joints]
    frames = []
    for i in range(len(ticks)):
        skeletons = [dict(slot=2, state=2, id=17, quality=i % 16, p=pos[i, index], s=st[i, index])]
        if i % 3 == 0:
            skeletons.append(dict(slot=5, state=1, id=18, quality=0, p=np.zeros((20, 3)), s=np.zeros(20, int)))
        frames.append(dict(ms=10_000 + (int(ticks[i]) - int(ticks[0])) // 10_000, floor=(0.0, 0.97, -0.24, 0.9),
                           skeletons=skeletons))
    return frames


def write_kinect10_frames(path: Path, frames) -> Path:
    lines = [f"kinect10-standin 1 {len(frames)}"]
    for f in frames:
        lines.append("F %d %.7g %.7g %.7g %.7g %d" % ((f["ms"],) + tuple(f["floor"]) + (len(f["skeletons"]),)))
        for s in f["skeletons"]:
            lines.append(f"S {s['slot']} {s['state']} {s['id']} {s['quality']}")
            lines.extend("%.7g %.7g %.7g %d" % (p[0], p[1], p[2], st) for p, st in zip(s["p"], s["s"]))
    path.write_text("\n".join(lines) + "\n")
    return path


def standin_calls(lib) -> list[str]:
    """The SDK calls a stand-in library logged, in order (empty before the first)."""
    return lib.log_path.read_text().splitlines() if lib.log_path.exists() else []


def collect_frames(source, n: int) -> list:
    """The first ``n`` frames of a started source, which is closed once it has given them."""
    out = []
    for frame in source.frames():
        out.append(frame)
        if len(out) == n:
            source.close()
    return out


def run_reader(argv, env_extra, *, until_frames: int, timeout: float = 30.0):
    """Start the real reader subprocess, read protocol lines until ``until_frames`` frames (or its exit),
    then close its stdin. Returns ``(messages, returncode, stderr)``; messages are decoded JSON objects."""
    import json
    import os
    import queue
    import sys
    import threading
    import time

    repo = HERE.parents[1]
    env = dict(os.environ, **env_extra)
    env["PYTHONPATH"] = str(repo) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.Popen([sys.executable, "-m", "kinect_retarget.reader", *argv], cwd=repo, env=env,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    lines: queue.Queue = queue.Queue()

    def pump():
        for raw in proc.stdout:
            lines.put(raw)
        lines.put(None)

    threading.Thread(target=pump, daemon=True).start()
    messages, frames, deadline, ended = [], 0, time.monotonic() + timeout, False
    try:
        while frames < until_frames and time.monotonic() < deadline:
            try:
                raw = lines.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if raw is None:
                ended = True
                break
            messages.append(json.loads(raw))
            frames += messages[-1].get("type") == "frame"
        try:
            proc.stdin.close()
        except OSError:  # it already exited
            pass
        proc.wait(timeout=10)
        while not ended:
            raw = lines.get(timeout=5)
            if raw is None:
                break
            messages.append(json.loads(raw))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return messages, proc.returncode, proc.stderr.read().decode("utf-8", "replace")
