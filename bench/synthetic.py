"""Deterministic benchmark material, numpy only: moving synthetic bodies, YBot's rest skeleton, the core frames/s.

Repository only (``test_blend/data`` is not in the extension).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, process_many
from kinect_retarget.core.retarget import RetargetRig, bind_preset
from kinect_retarget.core.rig import RestData
from kinect_retarget.core.skeleton import CANONICAL, J, NUM_JOINTS
from kinect_retarget.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def synthetic_bodies(n_performers: int, n_frames: int, *, fps: float = 30.0, seed: int = 0) -> np.ndarray:
    """Deterministic moving bodies ``(P, F, 25, 3)`` in Blender world for benchmarks: arm waves, knee bends, turns."""
    rest = {
        "SpineBase": (0, 0, 0.95), "SpineMid": (0, 0.01, 1.20), "SpineShoulder": (0, 0.02, 1.45),
        "Neck": (0, 0.02, 1.53), "Head": (0, 0.0, 1.65),
        "ShoulderLeft": (0.18, 0.02, 1.42), "ElbowLeft": (0.42, 0.02, 1.40), "WristLeft": (0.64, 0.0, 1.40),
        "HandLeft": (0.70, 0.0, 1.40), "HandTipLeft": (0.78, 0.0, 1.40), "ThumbLeft": (0.70, -0.05, 1.38),
        "HipLeft": (0.09, 0.0, 0.92), "KneeLeft": (0.10, -0.01, 0.52), "AnkleLeft": (0.10, 0.02, 0.10),
        "FootLeft": (0.10, -0.10, 0.04),
    }
    base = np.zeros((NUM_JOINTS, 3))
    for name, p in rest.items():
        base[J[name]] = p
        twin = name.replace("Left", "Right")
        if twin != name:
            base[J[twin]] = (-p[0], p[1], p[2])
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / fps
    out = np.empty((n_performers, n_frames, NUM_JOINTS, 3))
    for k in range(n_performers):
        phase = rng.uniform(0, 2 * np.pi)
        body = np.broadcast_to(base, (n_frames, NUM_JOINTS, 3)).copy()
        wave = 0.5 * np.sin(2 * np.pi * 0.7 * t + phase)
        for side, sign in (("Left", 1.0), ("Right", -1.0)):
            sh = body[:, J["Shoulder" + side]]
            for j in ("Elbow", "Wrist", "Hand", "HandTip", "Thumb"):
                v = body[:, J[j + side]] - sh
                c, s = np.cos(sign * wave), np.sin(sign * wave)
                body[:, J[j + side], 0] = sh[:, 0] + c * v[:, 0] - s * v[:, 2] * sign
                body[:, J[j + side], 2] = sh[:, 2] + s * v[:, 0] * sign + c * v[:, 2]
        yaw = 0.6 * np.sin(2 * np.pi * 0.2 * t + phase)
        c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
        x, y = body[..., 0].copy(), body[..., 1].copy()
        body[..., 0], body[..., 1] = c * x - s * y, s * x + c * y
        body[..., 0] += 1.2 * (k - (n_performers - 1) / 2)
        body += rng.normal(0, 0.003, size=body.shape)
        out[k] = body
    assert out.shape[2] == len(CANONICAL)
    return out


def default_benchmark_rig() -> RetargetRig:
    """The Mixamo preset on YBot's measured rest skeleton (``test_blend/data/ybot_rest.json``)."""
    path = REPO / "test_blend" / "data" / "ybot_rest.json"
    if not path.is_file():
        raise ConfigError(f"benchmark rig data {path} is missing (it ships with the repository, not the extension)")
    d = json.loads(path.read_text(encoding="utf-8"))
    names = [b["name"] for b in d["bones"]]
    parents = [names.index(b["parent"]) if b["parent"] else -1 for b in d["bones"]]
    rest = RestData(names, parents, np.array([b["matrix_local"] for b in d["bones"]]),
                    np.array([b["tail"] for b in d["bones"]]), np.array(d["object"]["matrix_world"]), name="YBot")
    return bind_preset(rest, "mixamo")[0]


def bench_core(n_performers: int = 1, n_frames: int = 300, *, rig: RetargetRig | None = None,
               settings: PipelineSettings | None = None) -> float:
    """Frames per second of the live numpy chain (filter → retarget → root) for ``n_performers`` at once.

    One frame = every performer updated through ``process_many``. No bpy.
    """
    rig = rig or default_benchmark_rig()
    bodies = synthetic_bodies(n_performers, n_frames)
    pipes = [PerformerPipeline(rig, settings or PipelineSettings(swaps_when_back_facing=False))
             for _ in range(n_performers)]
    process_many(pipes, 0.0, bodies[:, 0])  # warm-up (imports, calibration start)
    start = time.perf_counter()
    for f in range(1, n_frames):
        process_many(pipes, f / 30.0, bodies[:, f])
    return (n_frames - 1) / (time.perf_counter() - start)


__all__ = ["synthetic_bodies", "default_benchmark_rig", "bench_core"]
