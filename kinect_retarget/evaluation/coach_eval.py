"""Coach-mode evaluation: repetition counts, score consistency, view independence, wrong executions.

The trainer's reference is one repetition of real optical mocap (CMU 13_29).
The "performer" is the same mocap seen by the frozen Kinect simulator from
several cameras, so the sensor's view-dependent errors are in it. Wrong
executions are derived from the same mocap *before* the simulator:

* **shallow squat** — the hip, knee and ankle rotation channels and the root's
  drop are scaled by 0.5 toward the standing pose at the stretch's start;
* **rotation cut short** — the spine and root yaw channels of the twist are
  scaled by 0.4 toward the start pose;
* **wrong arm** — the whole body is mirrored left↔right (positions reflected
  through the body's sagittal plane, labels swapped), so a right-hand toe
  touch becomes a left-hand one.

Nothing here was tuned on these derived executions: the score's tolerance
(20°) and part weighting were fixed before they were made.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..core import coach
from ..core.skeleton import MIRROR, NUM_JOINTS, TRACKED, Body, Frame, Take, TakeHeader

CMU_13_29 = "CMU_13_29.bvh"

# name: reference stretch (s), performance stretch (s), expected repetitions, the derived wrong execution.
EXERCISES = {
    "squat": {"reference": (32.0, 34.6), "performance": (31.5, 38.2), "repetitions": 2,
              "wrong": ("shallow squat", "scale", {"joints": ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg",
                                                              "RightLeg", "RightFoot", "LowerBack"),
                                                   "factor": 0.5, "root_height": True})},
    "twist": {"reference": (4.4, 7.8), "performance": (4.2, 8.0), "repetitions": 1,
              "wrong": ("rotation cut short", "scale", {"joints": ("LowerBack", "Spine", "Spine1"),
                                                        "factor": 0.4, "root_rotation": True})},
    "toe_touch": {"reference": (16.0, 18.2), "performance": (15.8, 18.4), "repetitions": 1,
                  "wrong": ("wrong arm", "mirror", {})},
    "kick": {"reference": (23.4, 26.2), "performance": (23.2, 31.6), "repetitions": 3, "wrong": None},
}
VIEWS = (0.0, 30.0, 60.0)


def truth_take(bvh) -> Take:
    """A ground-truth take (Blender world, Kinect v2 joints) from a parsed ``io.bvh.Bvh``."""
    from ..io.bvh import kinect_positions

    pos = kinect_positions(bvh)
    states = np.full(NUM_JOINTS, TRACKED, dtype=np.int8)
    header = TakeHeader(joint_set="kinect_v2", fps=bvh.fps, source="bvh:derived", space="blender_world",
                        swaps_when_back_facing=False)
    return Take(header, [Frame(i * bvh.frame_time, i, [Body("0", pos[i], states.copy())])
                         for i in range(bvh.n_frames)])


def _ramp(n: int, start: int, end: int, edge: int) -> np.ndarray:
    """0 outside [start, end), 1 inside, with linear ramps of ``edge`` frames."""
    w = np.zeros(n)
    w[start:end] = 1.0
    for k in range(edge):
        a = (k + 1) / (edge + 1)
        if start + k < n:
            w[start + k] = min(w[start + k], a)
        if end - 1 - k >= 0:
            w[end - 1 - k] = min(w[end - 1 - k], a)
    return w


def scaled_motion(bvh, joints, factor: float, start: float, end: float, *, root_height: bool = False,
                  root_rotation: bool = False):
    """A copy of ``bvh`` whose named joints' rotations move only ``factor`` as far from the pose at ``start``."""
    m = bvh.motion.copy()
    a, b = int(start / bvh.frame_time), int(end / bvh.frame_time)
    w = _ramp(len(m), a, b, int(0.3 / bvh.frame_time))[:, None]
    cols = []
    for name in joints:
        j = bvh.index(name)
        cols += [int(bvh.channel_start[j]) + k for k, c in enumerate(bvh.channels[j]) if c.endswith("rotation")]
    root = int(np.nonzero(bvh.parents < 0)[0][0])
    r0 = int(bvh.channel_start[root])
    for k, c in enumerate(bvh.channels[root]):
        if (root_height and c == "Yposition") or (root_rotation and c == "Yrotation"):
            cols.append(r0 + k)
    cols = np.array(cols)
    ref = m[a, cols]
    m[:, cols] = ref + (m[:, cols] - ref) * (1.0 - w * (1.0 - factor))
    return replace(bvh, motion=m)


def mirrored(take: Take) -> Take:
    """The same motion done with the other side: reflected through the body's mean sagittal plane."""
    frames = []
    all_x = np.concatenate([f.bodies[0].positions[:, 0] for f in take.frames])
    cx = float(np.nanmean(all_x))
    for f in take.frames:
        b = f.bodies[0]
        p = b.positions[MIRROR].copy()
        p[:, 0] = 2 * cx - p[:, 0]
        frames.append(replace(f, bodies=[replace(b, positions=p, states=b.states[MIRROR])]))
    return Take(take.header, frames)


def seen_by_kinect(truth: Take, yaw: float, seed: int):
    """World-space ``(times, positions)`` of ``truth`` as the simulated Kinect reports it, labels restored.

    The back-facing relabel of the turning filter runs first, as it does live:
    coach mode scores the body the pipeline sees.
    """
    from ..core.simulator import simulate_take
    from ..io.manifest import world_arrays

    take, _ = simulate_take(truth, camera_yaw_deg=yaw, seed=seed)
    t, p, s = world_arrays(take)
    return t, relabelled(t, p, s)


def relabelled(t: np.ndarray, p: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Positions ``(F, 25, 3)`` with the sensor's back-facing left/right swap undone (NaN frames kept)."""
    from ..core.turning import TurningFilter, TurningSettings

    filt = TurningFilter(TurningSettings(swaps=True))
    out = p.copy()
    for i in range(len(t)):
        if not np.isfinite(p[i, 0]).all():
            continue
        out[i], st = filt.relabel(t[i], p[i], s[i])
        filt.update(t[i], out[i], st)
    return out


def _score(ref: coach.Reference, t: np.ndarray, p: np.ndarray, stretch) -> list[coach.RepScore]:
    sel = (t >= stretch[0]) & (t <= stretch[1])
    ts, a = coach.angle_series(t[sel], p[sel], ref.fps)
    return coach.score_repetitions(ref, ts, a)


def auc(positive: list[float], negative: list[float]) -> float:
    """ROC AUC: the chance a correct execution outscores a wrong one (ties count half)."""
    if not positive or not negative:
        return float("nan")
    pos, neg = np.array(positive)[:, None], np.array(negative)[None, :]
    return float((pos > neg).mean() + 0.5 * (pos == neg).mean())


def run(samples: Path, seeds=(1, 2)) -> dict:
    """Every figure of the coach section of docs/EVALUATION.md."""
    from ..io.bvh import read_bvh

    bvh = read_bvh(samples / "bvh" / CMU_13_29)
    truth = truth_take(bvh)
    t0, p0, _ = truth.arrays()
    out: dict = {"exercises": {}, "views_deg": list(VIEWS)}
    all_good, all_bad = [], []
    for name, ex in EXERCISES.items():
        ref = coach.make_reference(name, t0, p0, *ex["reference"])
        good, counts, by_view, hints = [], [], {}, []
        for yaw in VIEWS:
            for seed in seeds:
                t, p = seen_by_kinect(truth, yaw, seed)
                reps = _score(ref, t, p, ex["performance"])
                counts.append(len(reps))
                good += [r.score for r in reps]
                by_view.setdefault(yaw, []).extend(r.score for r in reps)
        row = {"reference_s": list(ex["reference"]), "expected_repetitions": ex["repetitions"],
               "counted": counts, "counts_exact": all(c == ex["repetitions"] for c in counts),
               "correct_scores": good, "correct_mean": float(np.mean(good)) if good else None,
               "correct_spread": float(np.std(good)) if good else None,
               "by_view": {str(k): float(np.mean(v)) for k, v in by_view.items() if v}}
        vals = list(row["by_view"].values())
        row["view_range"] = float(max(vals) - min(vals)) if vals else None
        if ex["wrong"]:
            label, kind, opts = ex["wrong"]
            if kind == "scale":
                wrong_truth = truth_take(scaled_motion(bvh, opts["joints"], opts["factor"], *ex["performance"],
                                                       root_height=opts.get("root_height", False),
                                                       root_rotation=opts.get("root_rotation", False)))
            else:
                wrong_truth = mirrored(truth)
            bad = []
            for yaw in VIEWS:
                for seed in seeds:
                    t, p = seen_by_kinect(wrong_truth, yaw, seed + 100)
                    reps = _score(ref, t, p, ex["performance"])
                    bad += [r.score for r in reps]
                    hints += [r.hint for r in reps]
            row.update({"wrong_execution": label, "wrong_scores": bad,
                        "wrong_mean": float(np.mean(bad)) if bad else None, "auc": auc(good, bad),
                        "wrong_hints": sorted(set(hints))})
            all_good += good
            all_bad += bad
        out["exercises"][name] = row
    out["auc_all"] = auc(all_good, all_bad)
    return out


def table(result: dict) -> str:
    """A Markdown table of ``run``'s result."""
    lines = ["| exercise | reps expected | counted (6 runs) | correct: mean ± spread | score range over 0/30/60° "
             "| wrong execution | wrong: mean | ROC AUC |", "|---|---|---|---|---|---|---|---|"]
    for name, r in result["exercises"].items():
        wrong = r.get("wrong_execution", "—")
        wm = f"{r['wrong_mean']:.1f}" if r.get("wrong_mean") is not None else "—"
        a = f"{r['auc']:.2f}" if r.get("auc") is not None and np.isfinite(r.get("auc", np.nan)) else "—"
        cm = f"{r['correct_mean']:.1f} ± {r['correct_spread']:.1f}" if r["correct_mean"] is not None else "—"
        vr = f"{r['view_range']:.1f}" if r["view_range"] is not None else "—"
        lines.append(f"| {name} | {r['expected_repetitions']} | {r['counted']} | {cm} | {vr} | {wrong} | {wm} | {a} |")
    lines.append(f"\nAll wrong executions against all correct ones: ROC AUC {result['auc_all']:.2f}.")
    return "\n".join(lines)
