"""Variants of the coach's pose normaliser on UI-PRMD, for choosing them on subjects s01–s05 (docs/EVALUATION.md §7).

    python tools/coach_pose_variants.py cache CACHE [--movements 2-10] [--subjects 1-5]  # angle_series of every episode
    python tools/coach_pose_variants.py auc CACHE --subjects 1-5 shipped joint:own=0.15 speed:speed=1
    python tools/coach_pose_variants.py features CACHE                          # what predicts a subject's spread
    python tools/coach_pose_variants.py angles CACHE --movements 4              # what an incorrect repetition changes

CACHE is a folder outside the project (UI-PRMD is research-use data: nothing derived from it is committed).
``cache`` stores, per movement and subject, the reference (``coach_uiprmd.Subject``) and every scored
episode's ``coach.angle_series`` with its pose, and the plain DTW baseline's mark. ``auc`` prints per movement
the AUC of correct against incorrect (variant / plain DTW) and the pooled AUC, as ``coach_uiprmd`` protocols
it, for each variant: ``shipped`` is ``coach.pose_deviation``; ``joint:own=S`` divides each joint's soft
distance by ``POSE_NOISE_M + (1 − S)·mean motion + S·its own motion``; ``speed:speed=K`` adds ``K`` × the
reference's mean joint speed per sample to the shipped normaliser (also ``joint:own=S:speed=K``). A variant
is scored on one whole-take repetition (as ``score`` scores these single-repetition takes).
"""

from __future__ import annotations

import argparse
import pickle
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from kinect_retarget import coach_report  # noqa: E402 - the checkout's own package, found through REPO
from kinect_retarget.core import coach  # noqa: E402
from kinect_retarget.evaluation import coach_uiprmd  # noqa: E402
from kinect_retarget.evaluation.coach_eval import auc  # noqa: E402
from kinect_retarget.io.manifest import world_arrays  # noqa: E402


def _range(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def _path(cache: Path, m: int, s: int) -> Path:
    return cache / f"m{m:02d}_s{s:02d}.pkl"


def build_cache(root: Path, cache: Path, movements, subjects) -> None:
    cache.mkdir(parents=True, exist_ok=True)
    for m in movements:
        for s in subjects:
            if _path(cache, m, s).exists():
                continue
            subj = coach_uiprmd.Subject(root, m, s)
            takes = {}
            for incorrect, e, take in subj.scored():
                t, p, st = world_arrays(take)
                takes[(incorrect, e)] = (coach.angle_series(t, p, st, subj.ref.fps, with_pose=True,
                                                            **coach_report.sensor_flags(take)), subj.baseline(take))
            with open(_path(cache, m, s), "wb") as fh:
                pickle.dump({"ref": subj.ref, "takes": takes}, fh)
            print(f"m{m:02d} s{s:02d} cached", flush=True)


def _load(cache: Path, m: int, s: int) -> dict:
    with open(_path(cache, m, s), "rb") as fh:  # written by build_cache on this machine
        return pickle.load(fh)


def _speed(ref: coach.Reference) -> float:
    """The reference's mean joint speed per sample (m): how far a one-sample misalignment moves a joint."""
    return float(np.linalg.norm(np.diff(ref.pose, axis=0), axis=-1).mean())


def deviation(ref: coach.Reference, pose: np.ndarray, pose_conf: np.ndarray, own: float, speed: float) -> float:
    """``coach.pose_deviation``'s value with the variant's normaliser (own = speed = 0: the shipped one)."""
    pose = coach._turned_onto(np.asarray(pose, float), ref.pose)
    d = np.linalg.norm(pose[:, None] - ref.pose[None], axis=-1)
    e = coach.POSE_JOINT_ERROR_M
    scale = coach.POSE_NOISE_M + coach.POSE_SHARE * ((1 - own) * ref.pose_motion.mean() + own * ref.pose_motion) \
        + speed * _speed(ref)
    w = coach.confidence_weight(pose_conf) + 1e-6
    distance, _ = coach.dtw(((np.sqrt(d ** 2 + e ** 2) - e) / scale * w[:, None]).sum(-1) / w.sum(-1)[:, None])
    stretch = max(len(pose) / ref.length, ref.length / len(pose))
    return distance * stretch ** coach.TIMING_EXPONENT


def _variant(spec: str):
    kind, *kv = spec.split(":")
    opts = {k: float(v) for k, v in (x.split("=") for x in kv)}
    if kind == "shipped":
        return lambda ref, ser: coach.pose_deviation(ref, ser[3], ser[4]).value
    own = opts.get("own", 0.0) if kind == "joint" else 0.0
    return lambda ref, ser: deviation(ref, ser[3], ser[4], own, opts.get("speed", 0.0))


def aucs(cache: Path, movements, subjects, spec: str) -> str:
    value = _variant(spec)
    cells, pos, neg = [], [], []
    for m in movements:
        marks = {False: [], True: []}
        base = {False: [], True: []}
        for s in subjects:
            d = _load(cache, m, s)
            for (incorrect, _e), (ser, b) in d["takes"].items():
                marks[incorrect].append(-value(d["ref"], ser))
                base[incorrect].append(b)
        cells.append(f"m{m:02d} {auc(marks[False], marks[True]):.3f}/{auc(base[False], base[True]):.3f}")
        pos += marks[False]
        neg += marks[True]
    return f"{spec}: " + " ".join(cells) + f" pooled {auc(pos, neg):.3f}"


def features(cache: Path, movements, subjects) -> None:
    """Within-movement correlation of log(median correct deviation) with features of the reference."""
    rows = []
    for m in movements:
        for s in subjects:
            d = _load(cache, m, s)
            ref = d["ref"]
            correct = [coach.pose_deviation(ref, ser[3], ser[4]).value for (inc, _), (ser, _b) in d["takes"].items()
                       if not inc]
            jitter = np.linalg.norm(ref.pose[2:] - 2 * ref.pose[1:-1] + ref.pose[:-2], axis=-1).mean()
            size = np.linalg.norm(ref.pose[:, coach.POSE_JOINTS.index("Head")], axis=-1).mean()
            rows.append((m, np.median(correct), ref.length, ref.pose_motion.mean(), jitter, _speed(ref), size))
    a = np.array(rows)
    for k, name in enumerate(("length", "motion", "jitter", "speed", "size"), start=2):
        x, y = np.log(a[:, k]), np.log(a[:, 1])
        for m in movements:
            sel = a[:, 0] == m
            x[sel] -= x[sel].mean()
            y[sel] -= y[sel].mean()
        print(f"{name}: correlation {np.corrcoef(x, y)[0, 1]:.2f}")


def angles(cache: Path, movements, subjects) -> None:
    """Per subject, the angle readouts (5–95 % range, mean) an incorrect episode changes most, in correct spreads."""
    names = [f"range {a}" for a in coach.ANGLES] + [f"mean {a}" for a in coach.ANGLES]
    for m in movements:
        for s in subjects:
            f = {False: [], True: []}
            for (incorrect, _e), (ser, _b) in _load(cache, m, s)["takes"].items():
                a = ser[1]
                f[incorrect].append(np.concatenate([np.percentile(a, 95, 0) - np.percentile(a, 5, 0), a.mean(0)]))
            c, i = np.array(f[False]), np.array(f[True])
            z = (i.mean(0) - c.mean(0)) / (c.std(0) + 1.0)
            top = np.argsort(-np.abs(z))[:4]
            print(f"m{m:02d} s{s:02d}: " + "; ".join(f"{names[k]} {c.mean(0)[k]:.0f} → {i.mean(0)[k]:.0f}°"
                                                     for k in top))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("cache", "auc", "features", "angles"))
    ap.add_argument("cache", type=Path)
    ap.add_argument("variants", nargs="*", default=["shipped"])
    ap.add_argument("--root", type=Path, default=REPO.parent / "shared" / "data" / "ui_prmd")
    ap.add_argument("--movements", default="2-10")
    ap.add_argument("--subjects", default="1-5")
    args = ap.parse_intermixed_args(argv)
    movements, subjects = _range(args.movements), _range(args.subjects)
    if args.command == "cache":
        build_cache(args.root, args.cache, movements, subjects)
    elif args.command == "auc":
        for spec in args.variants:
            print(aucs(args.cache, movements, subjects, spec), flush=True)
    elif args.command == "features":
        features(args.cache, movements, subjects)
    else:
        angles(args.cache, movements, subjects)
    return 0


if __name__ == "__main__":
    sys.exit(main())
