"""Batch baking cost: persistent Blender workers against one ``bake`` process per take, locally and on Dask.

No bpy in this process: ``batch.run_batch`` bakes on headless Blender
subprocesses (``kinect_retarget.batch_worker``, or one ``bake`` each with
``persistent=False``). Per-take cost is a run's wall seconds ÷ its takes,
writing every ``.blend`` and dump included (worker start-up included too).
Every comparison is within this one run, since other processes share the
machine. The dumps of every run are compared array by array with each other
and with one-by-one ``bake`` commands.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from kinect_retarget.batch import BakeOptions, Limits, run_batch
from kinect_retarget.core.skeleton import Take
from kinect_retarget.io import read_take
from kinect_retarget.io.krec import write_krec
from kinect_retarget.errors import KinectRetargetError
from .takes import BENCH_RIG, REPO, simulated_takes

NTU_TAKES = 56_880  # NTU RGB+D 60: samples in the data set
SHARED_NTU = REPO.parent / "shared" / "data" / "ntu"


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


def _timed_batch(spec: str, out: Path, jobs: int | None, *, persistent: bool = True, scheduler: str | None = None,
                 options: BakeOptions | None = None, limits: Limits | None = None) -> dict:
    """One ``run_batch``: wall and CPU seconds (of the Blenders it waited for), per-take cost, memory."""
    cpu = _children_cpu_seconds()
    start = time.perf_counter()
    results = run_batch(spec, out, options or BakeOptions(rig=str(BENCH_RIG)), jobs=jobs, scheduler=scheduler,
                        progress=False, persistent=persistent, limits=limits)
    seconds = time.perf_counter() - start
    cpu = _children_cpu_seconds() - cpu
    failed = [r for r in results if r["status"] != "ok"]
    if failed:
        raise KinectRetargetError(f"bench: batch ({'persistent' if persistent else 'process per take'}, "
                                  f"--jobs {jobs}): {len(failed)} take(s) failed, first: "
                                  f"{failed[0]['take']}: {failed[0]['error']}")
    rss = [r["rss_mb"] for r in results if r.get("rss_mb")]  # in the order the takes finished
    steady = [r["seconds"] for r in results[1:]] or [r["seconds"] for r in results]
    return {"seconds": seconds, "cpu": cpu, "per_take": seconds / len(results), "results": results,
            "cpu_per_take": cpu / len(results), "steady": float(np.median(steady)),
            "names": sorted(r["name"] for r in results), "rss_first": rss[0] if rss else None,
            "rss_last": rss[-1] if rss else None, "rss_peak": max(rss) if rss else None,
            "frames": int(np.mean([r["frames"] for r in results]))}


def _one_frame_takes(sources: list[Path], folder: Path) -> None:
    """A 1-frame take of each source: its first frame with a body (the simulator can lose the body in a
    take's first frame: of 120 sources, ``sim_70`` has none there, and a take with no body does not bake)."""
    folder.mkdir(parents=True, exist_ok=True)
    for src in sources:
        take = read_take(src)
        first = next((f for f in take.frames if f.bodies), take.frames[0])
        write_krec(folder / src.name, Take(take.header, [replace(first, t=0.0, seq=0)]))


def _same(runs: list[tuple[Path, list[str]]]) -> bool:
    """Every run's dump of every take equals the first run's."""
    (first, names), rest = runs[0], runs[1:]
    return all(_dumps_equal(first / n / f"{n}.npz", folder / n / f"{n}.npz") for folder, _ in rest for n in names)


def _dask_run(spec: str, out: Path) -> dict | None:
    try:
        from distributed import LocalCluster
    except ImportError:
        return None
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        return _timed_batch(spec, out, None, scheduler=cluster.scheduler_address)


def batch_speedup(n_takes: int, *, seconds_per_take: float = 2.5, check_alone: int = 3) -> dict:
    """Per-take cost of 1-, 75- and 1,000-frame takes, persistent workers against one process per take;
    the ``--jobs 2`` speed-up of both; worker memory over a long run; the Dask path on a local cluster of 2
    workers; ``batch_outputs_identical`` over every run and ``check_alone`` one-by-one bakes."""
    few = max(1, n_takes // 2)
    long_n = 3 * n_takes
    f: dict = {}
    with tempfile.TemporaryDirectory(prefix="kr-bench-batch-") as tmp:
        tmp = Path(tmp)
        takes = simulated_takes(tmp / "t75", n_takes, seconds=seconds_per_take)
        t75 = str(tmp / "t75" / "*.krec")
        simulated_takes(tmp / "t1000", max(1, n_takes // 10), seconds=1000 / 30)
        t1000 = str(tmp / "t1000" / "*.krec")
        _one_frame_takes(simulated_takes(tmp / "t1src", long_n, seconds=2 / 30), tmp / "t1")
        for src, dst, k in (("t1", "t1few", few), ("t75", "t75few", few)):
            (tmp / dst).mkdir()
            for p in sorted((tmp / src).glob("*.krec"))[:k]:
                (tmp / dst / p.name).write_bytes(p.read_bytes())
        t75few = str(tmp / "t75few" / "*.krec")

        pj1 = _timed_batch(t75, tmp / "p1", 1)
        pj2 = _timed_batch(t75, tmp / "p2", 2)
        oj1 = _timed_batch(t75few, tmp / "o1", 1, persistent=False)
        oj2 = _timed_batch(t75few, tmp / "o2", 2, persistent=False)
        fk = _timed_batch(t75, tmp / "fk", 1, options=BakeOptions(rig=str(BENCH_RIG), no_ik=True))
        long = _timed_batch(str(tmp / "t1" / "*.krec"), tmp / "l1", 1, limits=Limits(recycle_after=10 ** 6))
        one = _timed_batch(str(tmp / "t1few" / "*.krec"), tmp / "s1", 1, persistent=False)
        kp = _timed_batch(t1000, tmp / "k1", 1)
        ko = _timed_batch(t1000, tmp / "ko", 1, persistent=False)
        dask = _dask_run(t75, tmp / "dask")
        ntu = None
        if SHARED_NTU.is_dir() and list(SHARED_NTU.glob("*.skeleton")):
            ntu = _timed_batch(str(SHARED_NTU / "*.skeleton"), tmp / "ntu", 1)

        names = pj1["names"]
        identical = _same([(tmp / "p1", names), (tmp / "p2", names)] + ([(tmp / "dask", names)] if dask else []))
        identical = identical and _same([(tmp / "p1", oj1["names"]), (tmp / "o1", oj1["names"]),
                                         (tmp / "o2", oj1["names"])])
        identical = identical and _same([(tmp / "k1", kp["names"]), (tmp / "ko", kp["names"])])
        identical = identical and _same([(tmp / "l1", one["names"]), (tmp / "s1", one["names"])])
        by_stem = {Path(r["take"]).stem: r["name"] for r in pj1["results"]}
        alone_checked = 0
        for take in takes[:check_alone]:
            name = by_stem[take.stem]
            alone = _bake_alone(take, tmp / "alone")
            identical = identical and _dumps_equal(alone, tmp / "p1" / name / f"{name}.npz")
            alone_checked += 1

    f.update({
        # the figures earlier benchmark runs reported (one process per take)
        "batch_speedup_2_jobs": oj1["seconds"] / oj2["seconds"], "batch_seconds_jobs_1": oj1["seconds"],
        "batch_seconds_jobs_2": oj2["seconds"], "batch_cores_busy_jobs_1": oj1["cpu"] / oj1["seconds"],
        "batch_takes": n_takes, "batch_takes_process": few, "batch_take_frames": pj1["frames"],
        "batch_outputs_identical": bool(identical), "batch_checked_one_by_one": alone_checked,
        # persistent workers against one process per take
        "batch_take_s_75": pj1["per_take"], "batch_take_s_75_process": oj1["per_take"],
        "batch_take_s_75_fk": fk["per_take"], "batch_take_s_75_steady": pj1["steady"],
        "batch_take_cpu_s_75": pj1["cpu_per_take"], "batch_take_cpu_s_75_process": oj1["cpu_per_take"],
        "batch_take_cpu_s_75_fk": fk["cpu_per_take"],
        "batch_take_s_1": long["per_take"], "batch_take_s_1_process": one["per_take"],
        "batch_takes_1": long_n, "batch_takes_1_process": few,
        "batch_take_s_1000": kp["per_take"], "batch_take_s_1000_process": ko["per_take"],
        "batch_takes_1000": len(kp["results"]), "batch_take_frames_1000": kp["frames"],
        "batch_persistent_gain_75": oj1["per_take"] / pj1["per_take"],
        "batch_speedup_2_jobs_persistent": pj1["seconds"] / pj2["seconds"],
        "batch_cores_busy_persistent_jobs_1": pj1["cpu"] / pj1["seconds"],
        "batch_cores_busy_persistent_jobs_2": pj2["cpu"] / pj2["seconds"],
        "batch_worker_rss_mb_first": long["rss_first"], "batch_worker_rss_mb_last": long["rss_last"],
        "batch_worker_rss_mb_peak": max(x for x in (long["rss_peak"], pj1["rss_peak"], kp["rss_peak"]) if x),
        "batch_ntu_hours_estimate": NTU_TAKES * pj2["per_take"] / 3600.0,
        "batch_ntu_hours_estimate_process": NTU_TAKES * oj2["per_take"] / 3600.0,
    })
    if dask:
        f.update({"batch_take_s_75_dask": dask["per_take"], "batch_dask_workers": 2})
    if ntu:
        f.update({"batch_take_s_ntu": ntu["per_take"], "batch_ntu_frames": ntu["frames"],
                  "batch_ntu_takes_measured": len(ntu["results"])})
    return f


def _profile_figures(f: dict, fmt, kind: str, total: str, pipeline_parts: tuple[str, ...]) -> str:
    """The profile row's figures: the stages' ``kind`` ("cpu" or "wall") seconds, ``pipeline_parts`` in brackets
    after the pipeline, the IK's parts after the IK, then ``total``."""
    v = lambda stage: fmt(f.get(f"batch_profile_{kind}_s_{stage}"), "", 3)
    pipeline = v("pipeline") + (f" ({', '.join(v(k) for k in pipeline_parts)})" if pipeline_parts else "")
    return (f"{v('read')} / {v('reload')} / {v('bind')} / {pipeline} / {v('ik')} ({v('ik_setup')}, {v('ik_copies')}, "
            f"{v('ik_eval')}) / {v('keys')} / {v('dump')} / {v('rest')} = {fmt(f.get(total), ' s', 3)}")


def table_rows(f: dict, fmt) -> list[tuple[str, str, str, str]]:
    """The batch rows of docs/BENCHMARKS.md (``fmt`` is the report's number formatter)."""
    s = lambda key, d=3: fmt(f.get(key), " s", d)
    x = lambda key, d=2: fmt(f.get(key), "×", d)
    rows = [
        (f"Batch, per take, {fmt(f.get('batch_take_frames'))}-frame takes ({fmt(f.get('batch_takes'))} / "
         f"{fmt(f.get('batch_takes_process'))}), `--jobs 1`: persistent workers / one process per take (gain)",
         "batch_take_s_75 / _process",
         f"{s('batch_take_s_75')} / {s('batch_take_s_75_process')} ({x('batch_persistent_gain_75', 1)})", "—"),
        ("  CPU seconds per take (the Blenders'): persistent / one process per take", "batch_take_cpu_s_75 / _process",
         f"{s('batch_take_cpu_s_75')} / {s('batch_take_cpu_s_75_process')}", "—"),
        ("  persistent, one take's own time once the worker runs (median)", "batch_take_s_75_steady",
         s("batch_take_s_75_steady"), "—"),
        ("  persistent, `--no-ik` (FK keys only): wall / CPU seconds per take", "batch_take_s_75_fk / batch_take_cpu_s_75_fk",
         f"{s('batch_take_s_75_fk')} / {s('batch_take_cpu_s_75_fk')}", "—"),
        (f"  where a persistent worker's CPU seconds go, per {fmt(f.get('batch_profile_frames'))}-frame take "
         f"({fmt(f.get('batch_profile_takes'))} takes): read take / reopen rig / bind preset / pipeline (of which "
         "plausibility gate, turning filter) / IK (of which set-up, rig copies, depsgraph solve) / keys / dump / "
         "rest (saving the `.blend`) = total",
         "batch_profile_cpu_s_*",
         _profile_figures(f, fmt, "cpu", "batch_profile_cpu_s_total", ("gate", "turning")), "—"),
        ("    the same stages' wall seconds (the worker's own clock, one thread waiting on Blender's): read / reopen"
         " / bind / pipeline / IK (set-up, copies, solve) / keys / dump / rest = take",
         "batch_profile_wall_s_*",
         _profile_figures(f, fmt, "wall", "batch_profile_wall_s", ()), "—"),
        (f"  1-frame takes: persistent ({fmt(f.get('batch_takes_1'))}) / process per take "
         f"({fmt(f.get('batch_takes_1_process'))})", "batch_take_s_1 / _process",
         f"{s('batch_take_s_1')} / {s('batch_take_s_1_process')}", "—"),
        (f"  {fmt(f.get('batch_take_frames_1000'))}-frame takes ({fmt(f.get('batch_takes_1000'))}): persistent / "
         "process per take", "batch_take_s_1000 / _process",
         f"{s('batch_take_s_1000')} / {s('batch_take_s_1000_process')}", "—"),
        ("  Dask, local cluster of 2 workers (persistent), per take", "batch_take_s_75_dask",
         s("batch_take_s_75_dask"), "—"),
    ]
    if f.get("batch_take_s_ntu") is not None:
        rows.append((f"  real NTU RGB+D takes ({fmt(f.get('batch_ntu_takes_measured'))}, "
                     f"{fmt(f.get('batch_ntu_frames'))} frames on average), persistent, per take",
                     "batch_take_s_ntu", s("batch_take_s_ntu"), "—"))
    rows += [
        ("Batch `--jobs 2` vs `--jobs 1` (wall time), persistent workers", "batch_speedup_2_jobs_persistent",
         x("batch_speedup_2_jobs_persistent"), "—"),
        ("  one process per take", "batch_speedup_2_jobs", x("batch_speedup_2_jobs"), "—"),
        ("  cores busy (CPU s ÷ wall s), persistent `--jobs 1` / `--jobs 2`",
         "batch_cores_busy_persistent_jobs_1 / _2",
         f"{fmt(f.get('batch_cores_busy_persistent_jobs_1'), '', 2)} / "
         f"{fmt(f.get('batch_cores_busy_persistent_jobs_2'), '', 2)}", "—"),
        (f"  worker memory over {fmt(f.get('batch_takes_1'))} takes: after the first / after the last / peak",
         "batch_worker_rss_mb_first / _last / _peak",
         f"{fmt(f.get('batch_worker_rss_mb_first'), ' MB', 0)} / {fmt(f.get('batch_worker_rss_mb_last'), ' MB', 0)}"
         f" / {fmt(f.get('batch_worker_rss_mb_peak'), ' MB', 0)}", "—"),
        (f"  NTU-size batch ({NTU_TAKES:,} takes like these) at `--jobs 2`: persistent / process per take",
         "batch_ntu_hours_estimate / _process",
         f"{fmt(f.get('batch_ntu_hours_estimate'), ' h', 1)} / {fmt(f.get('batch_ntu_hours_estimate_process'), ' h', 1)}",
         "—"),
        ("  outputs identical (every run, and one-by-one `bake`)", "batch_outputs_identical",
         fmt(f.get("batch_outputs_identical")), "—"),
    ]
    return rows


def method_note(f: dict, fmt) -> str:
    """How the batch rows are measured (a paragraph of docs/BENCHMARKS.md)."""
    return (
        "* **Batch** (`batch_*`): `batch.run_batch` over simulated Kinect v2 takes of `samples/bvh/CMU_13_29.bvh` "
        "(different camera angles and seeds) onto `test_blend/mixamo.blend` with the `bake` defaults (IK on), "
        "dump and `.blend` written for every take. Per-take cost is a run's wall seconds ÷ its takes, worker "
        "start-up included. Persistent workers (`kinect_retarget.batch_worker`) start Blender and load the rig "
        "once and reopen the pristine rig between takes; one process per take is `--process-per-take` (a fresh "
        "`bake` process each, what batches did before). The profile row is `bench/batch_profile.py` (the "
        "`batch_profile` part): one worker in a bpy process bakes "
        f"{fmt(f.get('batch_profile_takes'))} such takes after a first, uncounted one, and each stage's CPU seconds "
        "(`time.process_time`, Blender's threads included) are summed by wrapping the functions doing it; "
        "pipeline, IK and dump are the bake's own work, which no worker design removes. "
        "The 1-frame persistent figure is the long run "
        f"({fmt(f.get('batch_takes_1'))} takes on one worker, never recycled) whose resident memory after the first "
        "and the last take is the memory row. `--jobs 2` ÷ `--jobs 1` is wall time; beside it the Blenders' CPU "
        "seconds ÷ wall seconds: on 2 cores whatever one worker already keeps above 1 core busy (Blender's own "
        "threads evaluating the depsgraph), and whatever other processes take, `--jobs 2` cannot add. The Dask "
        "row is a `distributed.LocalCluster` of 2 worker processes (1 thread each) on this machine, cluster "
        "start-up not included. The NTU estimate is the number of NTU RGB+D 60 samples × the persistent `--jobs 2` "
        "per-take cost of these takes (NTU's clips are of similar length; its two-person actions cost more). "
        "The dumps of every run are compared array by array (persistent `--jobs 1`/`2`, process per take "
        f"`--jobs 1`/`2`, Dask; 1- and 1,000-frame runs across modes), and {fmt(f.get('batch_checked_one_by_one'))} "
        "takes are also baked alone with `bake` and compared."
    )
