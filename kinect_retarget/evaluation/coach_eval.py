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
(20°) and part weighting were fixed before they were made, and the
view-robust measures added for (the turning filter's yaws, the
tracking and visibility confidence, the range-of-motion term) were judged on
the correct executions' view ranges only; the wrong ones were then measured.
``angle_accuracy`` gives the single-camera accuracy of every angle.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ..coach_report import CMU_SOURCE, REFERENCE_SOURCES
from ..core import coach
from ..core.simulator import simulate_take
from ..core.skeleton import MIRROR, NUM_JOINTS, TRACKED, Body, Frame, Take, TakeHeader
from ..io.bvh import kinect_positions, read_bvh
from ..io.manifest import world_arrays

CMU_13_29 = CMU_SOURCE

# name: reference stretch (s), performance stretch (s), expected repetitions, the derived wrong execution.
EXERCISES = {
    "squat": {"reference": REFERENCE_SOURCES["squat"], "performance": (31.5, 38.2), "repetitions": 2,
              "wrong": ("shallow squat", "scale", {"joints": ("LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg",
                                                              "RightLeg", "RightFoot", "LowerBack"),
                                                   "factor": 0.5, "root_height": True})},
    "twist": {"reference": REFERENCE_SOURCES["twist"], "performance": (4.2, 8.0), "repetitions": 1,
              "wrong": ("rotation cut short", "scale", {"joints": ("LowerBack", "Spine", "Spine1"),
                                                        "factor": 0.4, "root_rotation": True})},
    "toe_touch": {"reference": REFERENCE_SOURCES["toe_touch"], "performance": (15.8, 18.4), "repetitions": 1,
                  "wrong": ("wrong arm", "mirror", {})},
    "kick": {"reference": REFERENCE_SOURCES["kick"], "performance": (23.2, 31.6), "repetitions": 3, "wrong": None},
}
VIEWS = (0.0, 30.0, 60.0)


def truth_take(bvh) -> Take:
    """A ground-truth take (Blender world, Kinect v2 joints) from a parsed ``io.bvh.Bvh``."""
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


def seen_by_kinect(truth: Take, yaw: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(times (F,), positions (F, 25, 3), states (F, 25))`` of ``truth`` as the simulated Kinect reports it.

    World space, with the sensor's labels (swapped when back-facing) and
    tracking states: coach mode restores the labels itself (its turning
    filter), as it does live.
    """
    take, _ = simulate_take(truth, camera_yaw_deg=yaw, seed=seed)
    return world_arrays(take)


def _score(ref: coach.Reference, t: np.ndarray, p: np.ndarray, s: np.ndarray | None, stretch, *,
           swaps: bool = True) -> list[coach.RepScore]:
    """Score the ``stretch`` (s) of a whole take; the turning filter runs over the whole take first, as live."""
    return _score_series(ref, coach.angle_series(t, p, s, ref.fps, swaps=swaps, with_pose=True), stretch)


def _score_series(ref: coach.Reference, series, stretch) -> list[coach.RepScore]:
    """Score the ``stretch`` (s) of an ``angle_series`` output ``(times, angles, confidence[, pose, pose conf])``."""
    ts, a, c = series[:3]
    pose, pose_conf = series[3:5] if len(series) > 3 else (None, None)
    sel = (ts >= stretch[0]) & (ts <= stretch[1])
    return coach.score_repetitions(ref, ts[sel], a[sel], c[sel], *(() if pose is None else (pose[sel], pose_conf[sel])))


def auc(positive: list[float], negative: list[float]) -> float:
    """ROC AUC: the chance a correct execution outscores a wrong one (ties count half)."""
    if not positive or not negative:
        return float("nan")
    pos, neg = np.array(positive)[:, None], np.array(negative)[None, :]
    return float((pos > neg).mean() + 0.5 * (pos == neg).mean())


VIEW_SEEDS = (3, 4, 5, 6)
"""Seeds of the second camera-angle check and of ``angle_accuracy`` (the main table uses the evaluation's)."""


def _wrong_truth(bvh, truth: Take, ex: dict) -> Take:
    _label, kind, opts = ex["wrong"]
    if kind == "mirror":
        return mirrored(truth)
    return truth_take(scaled_motion(bvh, opts["joints"], opts["factor"], *ex["performance"],
                                    root_height=opts.get("root_height", False),
                                    root_rotation=opts.get("root_rotation", False)))


def _view_range(by_view: dict) -> float | None:
    vals = [float(np.mean(v)) for v in by_view.values() if v]
    return float(max(vals) - min(vals)) if vals else None


def run(samples: Path, seeds=(1, 2), view_seeds=VIEW_SEEDS) -> dict:
    """Every figure of the coach section of docs/EVALUATION.md.

    One simulated take per camera yaw and seed holds every exercise; the
    wrong executions are simulated with their own seeds (``seed + 100``).
    ``view_seeds`` repeat the camera-angle check on more seeds.
    """
    bvh = read_bvh(samples / "bvh" / CMU_13_29)
    truth = truth_take(bvh)
    t0, p0, _ = truth.arrays()
    refs = {name: coach.make_reference(name, t0, p0, *ex["reference"], swaps=False) for name, ex in EXERCISES.items()}
    series = {(yaw, seed): coach.angle_series(*seen_by_kinect(truth, yaw, seed), with_pose=True)
              for yaw in VIEWS for seed in tuple(seeds) + tuple(view_seeds)}
    out: dict = {"exercises": {}, "views_deg": list(VIEWS), "seeds": list(seeds), "view_seeds": list(view_seeds)}
    all_good, all_bad = [], []
    for name, ex in EXERCISES.items():
        ref = refs[name]
        good, counts, by_view, held_out = [], [], {}, {}
        for yaw in VIEWS:
            for seed in seeds:
                reps = _score_series(ref, series[yaw, seed], ex["performance"])
                counts.append(len(reps))
                good += [r.score for r in reps]
                by_view.setdefault(yaw, []).extend(r.score for r in reps)
            for seed in view_seeds:
                held_out.setdefault(yaw, []).extend(r.score for r in
                                                    _score_series(ref, series[yaw, seed], ex["performance"]))
        row = {"reference_s": list(ex["reference"]), "expected_repetitions": ex["repetitions"],
               "counted": counts, "counts_exact": all(c == ex["repetitions"] for c in counts),
               "correct_scores": good, "correct_mean": float(np.mean(good)) if good else None,
               "correct_spread": float(np.std(good)) if good else None,
               "by_view": {str(k): float(np.mean(v)) for k, v in by_view.items() if v},
               "view_range": _view_range(by_view),
               "by_view_held_out": {str(k): float(np.mean(v)) for k, v in held_out.items() if v},
               "view_range_held_out": _view_range(held_out)}
        if ex["wrong"]:
            wrong_truth = _wrong_truth(bvh, truth, ex)
            bad, hints = [], []
            for yaw in VIEWS:
                for seed in seeds:
                    reps = _score(ref, *seen_by_kinect(wrong_truth, yaw, seed + 100), ex["performance"])
                    bad += [r.score for r in reps]
                    hints += [r.hint for r in reps]
            row.update({"wrong_execution": ex["wrong"][0], "wrong_scores": bad,
                        "wrong_mean": float(np.mean(bad)) if bad else None, "auc": auc(good, bad),
                        "wrong_hints": sorted(set(hints))})
            all_good += good
            all_bad += bad
        out["exercises"][name] = row
    out["auc_all"] = auc(all_good, all_bad)
    out["angles"] = angle_accuracy(t0, p0, {k: v for k, v in series.items() if k[1] in view_seeds})
    return out


def angle_accuracy(t0: np.ndarray, p0: np.ndarray, series: dict) -> dict:
    """Single-camera accuracy of every coach angle over the exercises' stretches, degrees.

    ``series``: ``{(camera yaw, seed): angle_series output}`` of the mocap
    ``(t0, p0)`` seen by the simulator. Per angle: ``error`` the mean
    |estimate − truth| over the reliable frames at each camera yaw and
    ``reliable`` their share; ``across_views`` the mean spread (max − min)
    of the three views' estimates at the same instant (frames reliable in
    all three); ``rom_across_views`` the mean spread across views of the
    range-of-motion readout (max − min over the reliable frames of each
    exercise's stretch), the figure a therapist comparing sessions needs.
    """
    t_true, a_true, _ = coach.angle_series(t0, p0, None, swaps=False, single_camera=False)
    seeds = sorted({seed for _yaw, seed in series})
    stretches = [ex["performance"] for ex in EXERCISES.values()]
    out = {}
    for k, angle in enumerate(coach.ANGLES):
        err = {yaw: [] for yaw in VIEWS}
        rel = {yaw: [] for yaw in VIEWS}
        spread, rom_spread = [], []
        for seed in seeds:
            for lo, hi in stretches:
                est, ok = [], []
                for yaw in VIEWS:
                    ts, a, c = series[yaw, seed][:3]
                    sel = (ts >= lo) & (ts <= hi)
                    truth = np.interp(ts[sel], t_true, a_true[:, k])
                    good = c[sel, k] >= coach.RELIABLE_CONFIDENCE
                    err[yaw].append(np.abs(a[sel, k] - truth)[good])
                    rel[yaw].append(good)
                    est.append(a[sel, k])
                    ok.append(good)
                n = min(len(e) for e in est)
                est = np.stack([e[:n] for e in est])
                ok = np.stack([o[:n] for o in ok])
                both = ok.all(0)
                if both.any():
                    spread.append(np.ptp(est[:, both], axis=0))
                roms = [np.ptp(e[o]) for e, o in zip(est, ok) if o.sum() >= 3]
                if len(roms) == len(VIEWS):
                    rom_spread.append(np.ptp(roms))
        out[angle] = {"error": {str(y): float(np.mean(np.concatenate(err[y]))) for y in VIEWS},
                      "reliable": {str(y): float(np.mean(np.concatenate(rel[y]))) for y in VIEWS},
                      "across_views": float(np.mean(np.concatenate(spread))) if spread else None,
                      "rom_across_views": float(np.mean(rom_spread)) if rom_spread else None}
    return out


def table(result: dict) -> str:
    """Markdown tables of ``run``'s result: the exercises, then the single-camera accuracy of each angle."""
    seeds = ", ".join(str(s) for s in result.get("view_seeds", []))
    lines = ["| exercise | reps expected | counted (6 runs) | correct: mean ± spread | score range over 0/30/60° "
             f"| same, seeds {seeds} | wrong execution | wrong: mean | ROC AUC |",
             "|---|---|---|---|---|---|---|---|---|"]
    fmt = lambda v, f=".1f": "—" if v is None or not np.isfinite(v) else format(v, f)
    for name, r in result["exercises"].items():
        cm = f"{r['correct_mean']:.1f} ± {r['correct_spread']:.1f}" if r["correct_mean"] is not None else "—"
        lines.append(f"| {name} | {r['expected_repetitions']} | {r['counted']} | {cm} | {fmt(r['view_range'])} "
                     f"| {fmt(r.get('view_range_held_out'))} | {r.get('wrong_execution', '—')} "
                     f"| {fmt(r.get('wrong_mean'))} | {fmt(r.get('auc'), '.2f')} |")
    lines.append(f"\nAll wrong executions against all correct ones: ROC AUC {result['auc_all']:.2f}.")
    hints = [f"{r['wrong_execution']}: " + " / ".join(f"“{h}”" for h in r["wrong_hints"])
             for r in result["exercises"].values() if r.get("wrong_hints")]
    if hints:
        lines.append("Hints given for the wrong executions — " + "; ".join(hints) + ".")
    if result.get("angles"):
        lines += ["", f"Single-camera accuracy per angle (seeds {seeds}, the four stretches): mean error against "
                      "the mocap on reliable frames at camera yaw 0/30/60° (share of frames reliable), spread of "
                      "the three views at the same instant, spread across views of the range-of-motion readout.",
                  "", "| angle | error 0° | error 30° | error 60° | across views | ROM readout across views |",
                  "|---|---|---|---|---|---|"]
        for angle, r in result["angles"].items():
            cells = [f"{r['error'][str(y)]:.1f} ({r['reliable'][str(y)] * 100:.0f} %)" for y in VIEWS]
            lines.append(f"| {angle} | " + " | ".join(cells) + f" | {fmt(r['across_views'])} "
                         f"| {fmt(r['rom_across_views'])} |")
    return "\n".join(lines)
