"""Live capture driven headless through the real reader, every frame of a take posed in order.

``CaptureSession.tick()`` poses the newest frame of each slot and skips the ones before it (live, the
character shows the present). A test that ticks by wall time therefore poses a different subset of
frames each run, more skipped the busier the machine. ``capture`` makes the run deterministic instead:
the reader subprocess replays the take (fast, no output-rate cap, so no frame is merged), and
``OneFramePerTick`` hands the session one received frame per ``drain()``, so the session poses every
frame of the take in order and the test ticks until the reader has delivered all of them.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import bpy
import numpy as np

from kinect_retarget.blender.capture.session import CaptureSession
from kinect_retarget.blender.rig.pose import evaluated_heads_tails
from kinect_retarget.blender.rig.rest import rest_data
from kinect_retarget.core.rootbounds import RigFrame
from kinect_retarget.core.skeleton import J, Take
from kinect_retarget.io import read_take
from kinect_retarget.io.krec import write_krec
from kinect_retarget.reader.client import ReaderClient

HANG_S = 300.0
"""Only a hung reader fails on this: the run itself never depends on wall time."""


def first_frames(take_path, n: int, out):
    """The first ``n`` frames of the take at ``take_path`` written as ``.krec`` to ``out`` (returned)."""
    full = read_take(take_path)
    write_krec(out, Take(full.header, full.frames[:n]))
    return out


class OneFramePerTick(ReaderClient):
    """The real reader client, whose ``drain()`` hands over the oldest received frame only."""

    def drain(self):
        with self._lock:
            return [self._pending.popleft()] if self._pending else []


@dataclass
class LiveRun:
    """Per slot ``heads (F, B, 3)`` world bone heads after each frame (``rest_data`` order; NaN where the
    slot was not posed by that frame), ``pelvis (F, 3)`` its input pelvis (Blender world, NaN: not
    tracked), ``sigma`` its root-motion σ at the end, ``frame`` its ``RigFrame``; ``frames`` ticked;
    ``session`` the stopped session (its faults and ids); ``take`` the recorded take's path (or None);
    ``x_axes`` per slot ``(F, B, 3)`` each pose bone's X axis in world after each frame (NaN: not posed)."""

    heads: list[np.ndarray]
    pelvis: list[np.ndarray]
    sigma: list[float]
    frame: list[RigFrame]
    frames: int
    session: CaptureSession
    take: object = None
    x_axes: list | None = None


def capture(slots, krec, *, speed: float = 4.0, take_dir=None) -> LiveRun:
    """Capture ``krec`` live onto the armatures of ``slots`` (``SlotConfig``s, in the open file); with
    ``take_dir``, record it there."""
    objects = [bpy.data.objects[c.armature] for c in slots]
    rests = [rest_data(o) for o in objects]
    client = OneFramePerTick(["--source", "replay", "--input", str(krec), "--speed", str(speed), "--max-fps", "0"],
                             silence_restart=None)
    session = CaptureSession(slots, client=client, take_dir=take_dir)
    posed: dict[int, np.ndarray] = {}
    session.ik_hook = lambda perf, result: posed.__setitem__(perf.index, result)
    heads = [[] for _ in slots]
    pelvis = [[] for _ in slots]
    axes = [[] for _ in slots]
    session.start()
    if take_dir is not None:
        session.start_recording()
    try:
        deadline = time.monotonic() + HANG_S
        while True:
            client.wait_for(lambda c: c.pending > 0 or c.status in ("ended", "failed", "closed"), timeout=5.0)
            if client.pending == 0 and client.status in ("ended", "failed", "closed"):
                break
            assert time.monotonic() < deadline, f"the reader hung: {client.stats()}"
            if client.pending == 0:
                continue
            posed.clear()
            session.tick()
            for k, (obj, rest) in enumerate(zip(objects, rests)):
                result = posed.get(k)
                if result is None:
                    heads[k].append(np.full((len(rest.bone_names), 3), np.nan))
                    pelvis[k].append(np.full(3, np.nan))
                    axes[k].append(np.full((len(rest.bone_names), 3), np.nan))
                    continue
                h, _t, names = evaluated_heads_tails(obj)
                at = {n: i for i, n in enumerate(names)}
                heads[k].append(h[[at[n] for n in rest.bone_names]])
                om = np.array(obj.matrix_world.to_3x3())
                axes[k].append(np.array([om @ np.array(obj.pose.bones[n].matrix.to_3x3().col[0])
                                         for n in rest.bone_names]))
                tracked = result.states[J["SpineBase"]] > 0
                pelvis[k].append(result.joints[J["SpineBase"]] if tracked else np.full(3, np.nan))
        assert client.status == "ended", client.stats()
        sigmas, frames = [], []
        for perf, rest in zip(session.performers, rests):
            driver = perf.driver
            sigmas.append(float(driver.pipeline.root.sigma))
            feet = tuple(driver.rig.bone_map.get(b, b) for b in driver.rig.preset.foot_bones.values())
            frames.append(RigFrame.from_rest(rest, driver.root_bone, feet))
    finally:
        take = session.stop()
    return LiveRun([np.array(h) for h in heads], [np.array(p) for p in pelvis], sigmas, frames,
                   len(heads[0]), session, take, [np.array(a) for a in axes])
