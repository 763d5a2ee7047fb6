"""The demo's takes and their live capture: the simulated CMU take, replays through the reader into a session.

Used by ``blender/demo.py`` (``python -m kinect_retarget demo``). Everything
live goes through the real path of docs/DESIGN.md#the-chain: ``python -m kinect_retarget.reader
--source replay`` in a subprocess → ``ReaderClient`` → ``CaptureSession.tick()``
(ticked here at a steady rate, since the bpy module has no event loop) → pose
bones, with the session recording the take it saw.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinect_retarget.core.skeleton import J, NUM_JOINTS, Body, Frame, Take, TakeHeader
from kinect_retarget.errors import ConfigError, ReaderError
from kinect_retarget.io.krec import read_krec, write_krec

REPO = Path(__file__).resolve().parents[1]

# The CMU clips (docs/DESIGN.md#data) joined into one simulated performance: a hop with a
# full turn (131_03: 475° of turning), then the squats of 13_29 (31.4–38.2 s).
TURN_CLIP = REPO / "samples" / "bvh" / "131_03.bvh"
SQUAT_CLIP = REPO / "samples" / "bvh" / "CMU_13_29.bvh"
SQUAT_WINDOW_S = (31.4, 38.2)
QUICK_TURN_WINDOW_S = (5.8, 8.2)  # --quick: the fastest part of the turn only
QUICK_SQUAT_WINDOW_S = (32.0, 33.6)
BLEND_S = 0.6  # seconds of linear blend between the two clips (after aligning place and facing)
LEAD_IN_S = 1.5
"""Seconds the performer stands still in the first pose before the clip starts, as a user does at the start
of a capture: the turning filter calibrates the frontal widths from the first facing second (docs/DESIGN.md#turning-filter)."""
SIM_SEED = 7
SIM_CAMERA_DISTANCE_M = 3.2

REAL_TAKE = REPO / "samples" / "labanotation" / "Ges01_wavehand.csv"
"""A real Kinect v2 recording (Microsoft Labanotation Suite, MIT): a person waving a hand."""


# ---------------------------------------------------------------- the simulated take


def _clip_joints(path: Path, window: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray, float]:
    """``(times (F,) s from 0, joints (F, 25, 3) Blender world metres, fps)`` of a BVH clip, cut to ``window``."""
    from kinect_retarget.io.bvh import bvh_to_take

    if not path.is_file():
        raise ConfigError(f"demo clip {path} is missing; the demo runs from a checkout of the repository")
    take = bvh_to_take(path)
    t, p, _ = take.arrays(take.body_ids[0])
    if window is not None:
        keep = (t >= window[0]) & (t <= window[1])
        t, p = t[keep], p[keep]
    return t - t[0], p, float(take.header.fps)


def _facing_deg(joints: np.ndarray) -> float:
    """Yaw (degrees) of the hip line ``HipLeft − HipRight`` of one ``(25, 3)`` world body."""
    d = joints[J["HipLeft"]] - joints[J["HipRight"]]
    return float(np.degrees(np.arctan2(d[1], d[0])))


def _rotz(points: np.ndarray, deg: float, centre: np.ndarray) -> np.ndarray:
    """``points (..., 3)`` turned by ``deg`` degrees about the vertical line through ``centre (3,)``."""
    a = np.radians(deg)
    c, s = np.cos(a), np.sin(a)
    out = points.copy()
    x, y = points[..., 0] - centre[0], points[..., 1] - centre[1]
    out[..., 0] = centre[0] + c * x - s * y
    out[..., 1] = centre[1] + s * x + c * y
    return out


def joined_truth_take(*, quick: bool = False) -> Take:
    """The turn-and-hop clip followed by the squat clip, as one ground-truth take (Blender world, 120 fps).

    It starts with ``LEAD_IN_S`` seconds standing still in the first pose.
    The squat clip is moved and turned so it starts where and as the first
    clip ends, and the two are joined by ``BLEND_S`` seconds of linear blend
    between the last and the first pose.
    """
    _, p1, fps = _clip_joints(TURN_CLIP, QUICK_TURN_WINDOW_S if quick else None)
    _, p2, _ = _clip_joints(SQUAT_CLIP, QUICK_SQUAT_WINDOW_S if quick else SQUAT_WINDOW_S)
    end, start = p1[-1], p2[0]
    p2 = _rotz(p2, _facing_deg(end) - _facing_deg(start), start[J["SpineBase"]])
    shift = end[J["SpineBase"]] - p2[0, J["SpineBase"]]
    shift[2] = 0.0
    p2 = p2 + shift
    n_blend = max(2, int(round(BLEND_S * fps)))
    w = np.linspace(0.0, 1.0, n_blend + 2)[1:-1, None, None]
    blend = (1 - w) * p1[-1] + w * p2[0]
    lead_in = np.repeat(p1[:1], int(round(LEAD_IN_S * fps)), axis=0)
    joints = np.concatenate([lead_in, p1, blend, p2])
    header = TakeHeader(joint_set="kinect_v2", space="blender_world", fps=fps, source="demo: CMU 131_03 + 13_29",
                        swaps_when_back_facing=False)
    frames = [Frame(t=i / fps, seq=i, bodies=[Body(id="cmu", positions=joints[i],
                                                   states=np.full(NUM_JOINTS, 2, dtype=np.int8))])
              for i in range(len(joints))]
    return Take(header, frames)


def write_simulated_take(path: Path, *, quick: bool = False) -> tuple[Path, dict]:
    """Simulate a Kinect v2 watching ``joined_truth_take``; write the take and its ``.truth.npz``; ``(path, truth)``."""
    from kinect_retarget.core.simulator import simulate_take, truth_path_for, write_truth

    take, truth = simulate_take(joined_truth_take(quick=quick), seed=SIM_SEED,
                                camera_distance=SIM_CAMERA_DISTANCE_M)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_krec(path, take)
    write_truth(truth_path_for(path), truth)
    return path, truth


def describe_truth(truth: dict) -> dict:
    """What the simulated performance holds, from its ground truth: the turn, the jumps and the squats.

    ``turn_deg``: range of the unwrapped pelvis yaw; ``jumps``: ``[(start s, end s, lift m)]`` where
    every foot and ankle is more than 8 cm above its usual height; ``squats``: ``[(start s, end s, depth m)]``
    where the pelvis is more than 25 cm below its median height.
    """
    t = np.asarray(truth["time"], dtype=np.float64)
    joints = np.asarray(truth["joints"], dtype=np.float64)
    feet = joints[:, [J["FootLeft"], J["FootRight"], J["AnkleLeft"], J["AnkleRight"]], 2].min(axis=1)
    lift = feet - np.nanpercentile(feet, 5)
    pelvis = joints[:, J["SpineBase"], 2]
    drop = np.nanmedian(pelvis) - pelvis
    yaw = np.asarray(truth["yaw_deg"], dtype=np.float64)

    def spans(mask, amount, min_frames=3):
        idx = np.flatnonzero(mask)
        out = []
        for run in np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1) if idx.size else []:
            if len(run) >= min_frames:
                out.append((float(t[run[0]]), float(t[run[-1]]), float(np.nanmax(amount[run]))))
        return out

    return {"turn_deg": float(np.nanmax(yaw) - np.nanmin(yaw)), "jumps": spans(lift > 0.08, lift),
            "squats": spans(drop > 0.25, drop)}


def write_real_take(path: Path, *, quick: bool = False) -> Path:
    """The real Kinect recording as a ``.krec`` (its first 2.5 s with ``quick``)."""
    from kinect_retarget.io import read_take

    take = read_take(REAL_TAKE)
    if quick:
        t0 = take.frames[0].t
        take = Take(take.header, [f for f in take.frames if f.t - t0 <= 2.5])
    write_krec(path, take)
    return Path(path)


# ---------------------------------------------------------------- live capture


@dataclass
class CaptureReport:
    """What one live replay did. ``fps_posed``: poses written per wall-clock second; latency in ms."""

    label: str
    take: Path
    recorded: Path
    duration_s: float
    wall_s: float
    ticks: int
    frames_received: int
    frames_recorded: int
    poses: int
    fps_posed: float
    latency_ms_p50: float
    latency_ms_p95: float
    reader_pid: int | None = None
    notes: list[str] = field(default_factory=list)


def capture_take(label: str, take_path: Path, armature: str, record_path: Path, *, speed: float = 1.0,
                 tick_hz: float = 30.0, slot_options: dict | None = None) -> CaptureReport:
    """Replay ``take_path`` through the reader subprocess into a live session posing ``armature``.

    The session is ticked at ``tick_hz`` until the reader reports the take
    ended and every frame was drained; it records what it received to
    ``record_path``. ``ReaderError`` when the reader fails or never finishes.
    """
    from kinect_retarget.reader import client as client_mod
    from kinect_retarget.blender.capture.session import CaptureSession, SlotConfig

    take = read_krec(take_path)
    duration = take.frames[-1].t - take.frames[0].t if take.frames else 0.0
    config = SlotConfig(armature=armature, **(slot_options or {}))
    args = ["--source", "replay", "--input", str(take_path), "--speed", f"{speed:g}"]
    session = CaptureSession([config], reader_args=args)
    Path(record_path).unlink(missing_ok=True)  # the demo rewrites its out/ folder
    session.start()
    try:
        session.start_recording(record_path)
        pid = session.client.pid
        ticks = poses = 0
        period = 1.0 / tick_hz
        start = time.perf_counter()
        deadline = start + duration / speed + 20.0
        next_tick = start
        while True:
            poses += session.tick()
            ticks += 1
            if session.reader_failed:
                raise ReaderError(f"the reader replaying {take_path} failed: {session.stats.last_error}")
            status = session.client.status
            if status in (client_mod.ENDED, client_mod.STOPPED) and session.client.pending == 0:
                break
            now = time.perf_counter()
            if now > deadline:
                raise ReaderError(f"the replay of {take_path} did not end within {deadline - start:.0f} s "
                                  f"(reader status {status!r})")
            next_tick += period
            time.sleep(max(0.0, next_tick - time.perf_counter()))
        wall = time.perf_counter() - start
        lat = session.latency_percentiles()
        stats = session.stats
        received, recorded = stats.frames_received, stats.frames_recorded
    finally:
        recorded_path = session.stop()
    if recorded_path is None:
        raise ReaderError(f"the session recorded nothing while replaying {take_path}")
    return CaptureReport(label, Path(take_path), Path(recorded_path), duration, wall, ticks, received, recorded,
                         poses, poses / wall if wall > 0 else 0.0, lat["latency_ms_p50"], lat["latency_ms_p95"], pid)


__all__ = ["CaptureReport", "capture_take", "joined_truth_take",
           "write_simulated_take", "write_real_take", "describe_truth", "REAL_TAKE", "TURN_CLIP", "SQUAT_CLIP"]
