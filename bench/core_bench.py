"""bpy-free benchmark parts: the numpy pipeline's frames/s, the action classifier's per-frame cost, receive latency.

Each returns plain floats for ``out/bench.json``. Times are
``time.perf_counter`` intervals after a warm-up; latencies are the reader's
``sent`` stamp to the client's receipt on the same clock.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from .synthetic import REPO, bench_core, synthetic_bodies
from kinect_retarget.coach_report import bundled_references
from kinect_retarget.core.coach import OnlineCoach, Reference
from kinect_retarget.errors import ReaderError


def core_fps(n_performers: int, n_frames: int) -> float:
    """Frames/s of camera → filter → retarget → root for ``n_performers`` at once (``bench.synthetic.bench_core``)."""
    return float(bench_core(n_performers, n_frames))


def classifier_cost(n_frames: int, *, model_path: str | os.PathLike | None = None) -> dict:
    """Cost of ``ActionRecognizer.push`` per frame on one performer's moving body.

    Returns ``classifier_ms_per_frame`` (mean over every pushed frame, the
    decisions included), ``classifier_ms_per_decision`` (mean of the pushes
    that ran the classifier), ``classifier_ms_p95`` and ``classifier_decisions``.
    """
    from kinect_retarget.core.actions import ActionModel, ActionRecognizer

    path = Path(model_path) if model_path else REPO / "kinect_retarget" / "models" / "actions_default.npz"
    recognizer = ActionRecognizer(ActionModel.load(path))
    bodies = synthetic_bodies(1, n_frames, seed=3)[0]
    costs = np.empty(n_frames)
    decided = np.zeros(n_frames, dtype=bool)
    for f in range(n_frames):
        before = recognizer._last_decision  # a new decision time means this push ran the classifier
        start = time.perf_counter()
        recognizer.push(f / 30.0, bodies[f])
        costs[f] = time.perf_counter() - start
        decided[f] = recognizer._last_decision != before
    ms = costs * 1000.0
    return {"classifier_ms_per_frame": float(ms.mean()),
            "classifier_ms_per_decision": float(ms[decided].mean()) if decided.any() else float("nan"),
            "classifier_ms_p95": float(np.percentile(ms, 95)), "classifier_decisions": int(decided.sum())}


def receive_latency(take_path: str | os.PathLike) -> dict:
    """p50/p95 ms from the reader's send stamp to receipt: ``take_path`` replayed at 30 fps by the real subprocess."""
    from .reader_bench import receive_latency as replay_once

    stats = replay_once(take_path, speed=1.0, timeout=300.0)
    if not stats.get("latency_samples"):
        raise ReaderError(f"the reader replaying {take_path} delivered no frames: {stats.get('last_error')}")
    return {"latency_recv_ms_p50": stats["latency_recv_ms_p50"], "latency_recv_ms_p95": stats["latency_recv_ms_p95"],
            "latency_recv_ms_mean": stats["latency_recv_ms_mean"], "latency_recv_frames": stats["frames"],
            "latency_recv_dropped": stats.get("dropped", 0)}


def coach_cost(n_frames: int) -> dict:
    """Cost of ``OnlineCoach.push`` per frame (its turning filter, angles and cyclic DTW column) at 30 fps.

    The bundled ``squat`` reference against the deterministic moving body of
    ``synthetic_bodies`` (knee bends, arm waves, turns). Returns
    ``coach_ms_per_frame`` (mean wall time over every push), ``coach_ms_p95``,
    ``coach_cpu_ms_per_frame`` (this process's CPU time over all pushes / their
    number: what the machine's other work inflates least) and ``coach_frames``.
    """
    coach = OnlineCoach(Reference.load(bundled_references()["squat"]))
    bodies = synthetic_bodies(1, n_frames, seed=5)[0]
    costs = np.empty(n_frames)
    cpu = time.process_time()
    for f in range(n_frames):
        start = time.perf_counter()
        coach.push(f / 30.0, bodies[f])
        costs[f] = time.perf_counter() - start
    cpu = time.process_time() - cpu
    ms = costs * 1000.0
    return {"coach_ms_per_frame": float(ms.mean()), "coach_ms_p95": float(np.percentile(ms, 95)),
            "coach_cpu_ms_per_frame": 1000.0 * cpu / n_frames, "coach_frames": int(n_frames)}
