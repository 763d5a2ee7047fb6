"""Benchmark inputs written to disk: moving-body takes for the reader, short simulated takes for batches.

No bpy. Bodies come from ``core.pipeline.synthetic_bodies`` (deterministic
arm waves and turns, Blender world metres), so every run measures the same
motion; batch takes are Kinect v2 simulations of a bundled CMU clip.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

import numpy as np

from .synthetic import synthetic_bodies
from kinect_retarget.core.skeleton import TRACKED, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import ConfigError
from kinect_retarget.io.krec import write_krec

REPO = Path(__file__).resolve().parents[1]
BENCH_RIG = REPO / "test_blend" / "mixamo.blend"
BATCH_BVH = REPO / "samples" / "bvh" / "CMU_13_29.bvh"


def synthetic_take(path: str | os.PathLike, n_performers: int, n_frames: int, *, fps: float = 30.0,
                   seed: int = 0) -> Path:
    """Write a ``.krec`` of ``n_performers`` moving bodies × ``n_frames`` at ``fps`` (space ``blender_world``)."""
    bodies = synthetic_bodies(n_performers, n_frames, fps=fps, seed=seed)  # (P, F, 25, 3)
    states = np.full(bodies.shape[2], TRACKED, dtype=np.int8)
    frames = [Frame(t=f / fps, seq=f, bodies=[Body(id=str(k + 1), positions=bodies[k, f], states=states.copy())
                                              for k in range(n_performers)])
              for f in range(n_frames)]
    header = TakeHeader(joint_set="kinect_v2", fps=fps, source="bench", space="blender_world",
                        swaps_when_back_facing=False, meta={"made_by": "bench"})
    return write_krec(path, Take(header, frames))


def simulated_takes(folder: str | os.PathLike, count: int, *, seconds: float = 2.5,
                    bvh: str | os.PathLike = BATCH_BVH) -> list[Path]:
    """``count`` short Kinect v2 simulations of ``bvh`` (each its own camera angle, seed and stretch) → ``.krec``."""
    from kinect_retarget.core.simulator import simulate_take
    from kinect_retarget.io.bvh import bvh_to_take

    if not Path(bvh).is_file():
        raise ConfigError(f"benchmark clip {bvh} is missing; it ships in samples/bvh of the repository")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    truth = bvh_to_take(bvh)
    fps = truth.header.fps or 30.0
    span = max(2, int(round(seconds * fps)))
    if len(truth.frames) < span:
        raise ConfigError(f"{bvh}: {len(truth.frames)} frames, fewer than the {span} a batch take needs")
    starts = np.linspace(0, len(truth.frames) - span, count).astype(int)
    out = []
    for k, start in enumerate(starts):
        piece = truth.frames[start:start + span]
        t0 = piece[0].t
        piece = [Frame(t=f.t - t0, seq=i, bodies=f.bodies) for i, f in enumerate(piece)]
        take, _ = simulate_take(Take(truth.header, piece), camera_yaw_deg=float((37 * k) % 360 - 180), seed=k)
        out.append(write_krec(folder / f"sim_{k:02d}.krec", take))
    return out


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else what ``platform`` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text(errors="replace").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(bpy_version: str | None = None) -> dict:
    """``cores``, ``cpu``, ``python``, ``bpy``, ``platform`` and ``memory_gb`` of this machine."""
    mem = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                mem = round(int(line.split()[1]) / 1024 / 1024, 1)
    except OSError:
        pass
    return {"cores": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version(),
            "bpy": bpy_version, "platform": platform.platform(), "memory_gb": mem}
