"""Measurements for docs/BENCHMARKS.md: action recognition latency after a transition, per-frame cost of the
classifier and the coach, and the per-tick cost of the NLA writes of an action slot.

``python -m demo.live_measure [--json OUT]`` runs the parts
that need no Blender (recognition latency on CMU 13_29 through the Kinect
simulator, classifier and coach cost per frame) in a plain interpreter;
``player_tick_cost`` needs bpy. Times are wall-clock on this machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

SAMPLES = Path(__file__).resolve().parents[1] / "samples"
# Stretches of CMU 13_29 (s) and the bundled model's label for each (kinect_retarget/models/actions_default.npz).
CMU_STRETCHES = (("twist", 4.4, 9.6), ("arm_raise", 9.6, 16.0), ("toe_touch", 16.0, 22.4), ("kick", 23.4, 31.6),
                 ("squat", 32.0, 38.2))


def recognition_latency(*, yaws=(0.0, 30.0), seeds=(1, 2)) -> dict:
    """Seconds from each stretch's start to the recognizer reporting its label (None: never within it).

    Also the cost of ``ActionRecognizer.push`` per frame (ms: mean over all
    frames, and over the frames where a decision was made).
    """
    from kinect_retarget.core.actions import ActionModel, ActionRecognizer
    from kinect_retarget.io.bvh import simulate_bvh
    from kinect_retarget.io.manifest import world_arrays
    from kinect_retarget.blender.actions.model import DEFAULT_MODEL

    model = ActionModel.load(DEFAULT_MODEL)
    runs, push_ms, decide_ms = [], [], []
    for yaw in yaws:
        for seed in seeds:
            take, _ = simulate_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh", camera_yaw_deg=yaw, seed=seed)
            t, p, s = world_arrays(take)
            rec = ActionRecognizer(model)
            labels = []
            for k in range(len(t)):
                before = rec._last_decision
                t0 = time.perf_counter()
                labels.append(rec.push(t[k], p[k], s[k]))
                dt = (time.perf_counter() - t0) * 1000.0
                push_ms.append(dt)
                if rec._last_decision != before:
                    decide_ms.append(dt)
            lat = {}
            for label, start, end in CMU_STRETCHES:
                hit = [t[k] for k in range(len(t)) if start <= t[k] <= end and labels[k] == label]
                lat[label] = None if not hit else round(float(hit[0] - start), 2)
            runs.append({"camera_yaw_deg": yaw, "seed": seed, "latency_s": lat})
    found = [v for r in runs for v in r["latency_s"].values() if v is not None]
    total = sum(len(r["latency_s"]) for r in runs)
    return {"runs": runs, "recognised": f"{len(found)}/{total}",
            "latency_s_median": float(np.median(found)) if found else None,
            "latency_s_max": float(np.max(found)) if found else None,
            "push_ms_mean": float(np.mean(push_ms)), "decision_ms_mean": float(np.mean(decide_ms)),
            "decision_ms_p95": float(np.percentile(decide_ms, 95)),
            "window_s": model.config.length, "hop_s": model.config.hop}


def coach_cost(reference: str = "squat", seconds: tuple = (31.5, 38.2)) -> dict:
    """ms per ``OnlineCoach.push`` on the simulated squats (every 30 fps frame; it samples at 15 fps)."""
    from kinect_retarget import coach_report
    from kinect_retarget.core import coach
    from kinect_retarget.io.bvh import simulate_bvh
    from kinect_retarget.io.manifest import world_arrays

    take, _ = simulate_bvh(SAMPLES / "bvh" / "CMU_13_29.bvh", seed=3)
    t, p, _s = world_arrays(take)
    sel = (t >= seconds[0]) & (t <= seconds[1])
    oc = coach.OnlineCoach(coach_report.load_reference(reference))
    ms = []
    for k in np.flatnonzero(sel):
        t0 = time.perf_counter()
        oc.push(t[k], p[k])
        ms.append((time.perf_counter() - t0) * 1000.0)
    return {"reference": reference, "repetitions": oc.repetitions, "push_ms_mean": float(np.mean(ms)),
            "push_ms_p95": float(np.percentile(ms, 95)), "push_ms_max": float(np.max(ms))}


def player_tick_cost(obj, player, ticks: int = 300) -> dict:
    """ms per ``ActionRigPlayer.update()`` (strip writes) and per depsgraph evaluation of the rig after it."""
    import bpy

    upd, ev = [], []
    for k in range(ticks):
        player.now = (player.now or 0.0) + 1.0 / 30.0
        t0 = time.perf_counter()
        player.update()
        t1 = time.perf_counter()
        bpy.context.view_layer.update()
        t2 = time.perf_counter()
        upd.append((t1 - t0) * 1000.0)
        ev.append((t2 - t1) * 1000.0)
    return {"update_ms_mean": float(np.mean(upd)), "evaluate_ms_mean": float(np.mean(ev)),
            "strips": len(player.strips) + (player.idle is not None)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args(argv)
    out = {"recognition": recognition_latency(), "coach": coach_cost()}
    print(json.dumps(out, indent=1))
    if args.json:
        args.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
