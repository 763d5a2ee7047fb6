"""Batch baking speed-up: the same simulated takes through ``batch.run_batch`` with ``--jobs 2`` and ``--jobs 1``.

No bpy in this process: every take is baked by its own headless ``bake``
subprocess (``kinect_retarget.batch``). The outputs of both runs are compared
array by array, and a few takes are also baked one by one with the plain
``bake`` command and compared with the batch's dumps .
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from kinect_retarget.batch import BakeOptions, run_batch
from kinect_retarget.errors import KinectRetargetError
from .takes import BENCH_RIG, REPO, simulated_takes


def _dumps_equal(a: Path, b: Path) -> bool:
    """Whether two ``bake --dump`` files hold the same arrays (NaN equal to NaN)."""
    with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
        if sorted(x.files) != sorted(y.files):
            return False
        for key in x.files:
            u, v = x[key], y[key]
            if u.shape != v.shape or u.dtype != v.dtype:
                return False
            same = np.array_equal(u, v, equal_nan=True) if u.dtype.kind in "fc" else np.array_equal(u, v)
            if not same:
                return False
    return True


def _bake_alone(take: Path, folder: Path) -> Path:
    """One take through ``python -m kinect_retarget bake`` on its own; returns its dump."""
    folder.mkdir(parents=True, exist_ok=True)
    dump = folder / f"{take.stem}.npz"
    cmd = [sys.executable, "-m", "kinect_retarget", "bake", str(take), "--rig", str(BENCH_RIG),
           "--out", str(folder / f"{take.stem}.blend"), "--dump", str(dump)]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    if proc.returncode != 0:
        raise KinectRetargetError(f"bench: bake of {take} failed ({proc.returncode}): "
                                  f"{proc.stderr.strip().splitlines()[-1:] or 'no message'}")
    return dump


def _children_cpu_seconds() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed_batch(takes_glob: str, out: Path, jobs: int) -> tuple[float, float, list[dict]]:
    """``(wall seconds, CPU seconds of the bake processes, results)`` of one ``run_batch``."""
    cpu = _children_cpu_seconds()
    start = time.perf_counter()
    results = run_batch(takes_glob, out, BakeOptions(rig=str(BENCH_RIG)), jobs=jobs, progress=False)
    seconds = time.perf_counter() - start
    cpu = _children_cpu_seconds() - cpu
    failed = [r for r in results if r["status"] != "ok"]
    if failed:
        raise KinectRetargetError(f"bench: batch with --jobs {jobs}: {len(failed)} take(s) failed, first: "
                                  f"{failed[0]['take']}: {failed[0]['error']}")
    return seconds, cpu, results


def batch_speedup(n_takes: int, *, seconds_per_take: float = 2.5, check_alone: int = 3) -> dict:
    """``batch_speedup_2_jobs`` = wall time of ``--jobs 1`` / ``--jobs 2`` over ``n_takes`` simulated takes,
    with ``batch_outputs_identical`` (both runs, and ``check_alone`` one-by-one bakes, give equal dumps)."""
    with tempfile.TemporaryDirectory(prefix="kr-bench-batch-") as tmp:
        tmp = Path(tmp)
        takes = simulated_takes(tmp / "takes", n_takes, seconds=seconds_per_take)
        pattern = str(tmp / "takes" / "*.krec")
        two_s, _, two = _timed_batch(pattern, tmp / "jobs2", 2)
        one_s, one_cpu, one = _timed_batch(pattern, tmp / "jobs1", 1)
        names = sorted(r["name"] for r in one)
        identical = all(_dumps_equal(tmp / "jobs1" / n / f"{n}.npz", tmp / "jobs2" / n / f"{n}.npz") for n in names)
        by_stem = {Path(r["take"]).stem: r["name"] for r in one}
        alone_checked = 0
        for take in takes[:check_alone]:
            name = by_stem[take.stem]
            alone = _bake_alone(take, tmp / "alone")
            identical = identical and _dumps_equal(alone, tmp / "jobs2" / name / f"{name}.npz")
            alone_checked += 1
    return {"batch_speedup_2_jobs": one_s / two_s, "batch_seconds_jobs_1": one_s, "batch_seconds_jobs_2": two_s,
            "batch_cores_busy_jobs_1": one_cpu / one_s, "batch_takes": n_takes, "batch_take_frames": int(round(seconds_per_take * 30)),
            "batch_outputs_identical": bool(identical), "batch_checked_one_by_one": alone_checked}
