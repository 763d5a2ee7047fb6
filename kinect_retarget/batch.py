"""Batch baking: many takes through the ``bake`` command on a local process pool or a Dask cluster.

Every take is baked by its own headless Blender process running exactly the
``bake`` command (bpy is one per process), so a batch's outputs are those of
one-by-one ``bake`` runs by construction, and a take that crashes Blender fails
alone. Each take's outputs go to ``OUT/<name>/``; they are written into a
temporary folder first and renamed into place when complete, so an
interrupted batch never leaves half-written output. A take whose outputs exist
and whose inputs (take, rig, options) did not change is skipped, so running an
interrupted batch again finishes only the remaining takes.

No bpy here: this module runs in the command-line process and on Dask workers.
"""

from __future__ import annotations

import csv
import glob
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .errors import ConfigError
from .io import read_take
from .reader.client import PACKAGE_DIR

STAMP = ".batch.json"
TMP_PREFIX = ".tmp-"
BAKE_FLAGS = ("no_filter", "no_ik", "no_root")


@dataclass
class BakeOptions:
    """The ``bake`` options every take of a batch shares (docs/DESIGN.md#command-line)."""

    rig: str
    armature: str | None = None
    preset: str = "auto"
    no_filter: bool = False
    no_ik: bool = False
    no_root: bool = False
    body: int | None = None
    dump: bool = True
    bvh: bool = False
    fbx: bool = False

    def bake_args(self, take: Path, out_dir: Path, name: str) -> list[str]:
        """Arguments of ``python -m kinect_retarget bake`` for one take, writing into ``out_dir``."""
        args = ["bake", str(take), "--rig", self.rig, "--out", str(out_dir / f"{name}.blend"),
                "--preset", self.preset]
        if self.armature:
            args += ["--armature", self.armature]
        if self.body is not None:
            args += ["--body", str(self.body)]
        for flag in BAKE_FLAGS:
            if getattr(self, flag):
                args.append("--" + flag.replace("_", "-"))
        if self.dump:
            args += ["--dump", str(out_dir / f"{name}.npz")]
        if self.bvh:
            args += ["--bvh", str(out_dir / f"{name}.bvh")]
        if self.fbx:
            args += ["--fbx", str(out_dir / f"{name}.fbx")]
        return args

    def outputs(self, name: str) -> list[str]:
        names = [f"{name}.blend"]
        names += [f"{name}.npz"] if self.dump else []
        names += [f"{name}.bvh"] if self.bvh else []
        names += [f"{name}.fbx"] if self.fbx else []
        return names


@dataclass
class TakeResult:
    """One row of the summary table."""

    take: str
    name: str
    status: str  # "ok", "skipped", "failed", "interrupted"
    frames: int | None = None
    seconds: float = 0.0
    error: str = ""


@dataclass
class BatchJob:
    """Everything a worker needs to bake one take; plain data so it travels to Dask workers."""

    take: str
    name: str
    out_root: str
    options: dict
    fingerprint: str
    timeout: float = 3600.0


# ---------------------------------------------------------------- inputs


def collect_takes(spec: str) -> list[Path]:
    """Takes named by a manifest JSON (docs/DESIGN.md#action-classifier layout: a list of ``{"file": …}``), a text list or a glob."""
    p = Path(spec)
    if p.is_file() and p.suffix.lower() == ".json":
        try:
            entries = json.loads(p.read_text())
        except json.JSONDecodeError as e:
            raise ConfigError(f"{p}: not valid JSON ({e.msg}, line {e.lineno})") from None
        if not isinstance(entries, list):
            raise ConfigError(f"{p}: a manifest is a JSON list of {{'file': …}} entries")
        takes = []
        for i, e in enumerate(entries):
            f = e.get("file") if isinstance(e, dict) else e if isinstance(e, str) else None
            if not isinstance(f, str):
                raise ConfigError(f"{p}: entry {i} has no 'file'")
            takes.append((p.parent / f).resolve())
        return _unique(takes)
    if p.is_file() and p.suffix.lower() == ".txt":
        lines = [ln.strip() for ln in p.read_text().splitlines()]
        return _unique([(p.parent / ln).resolve() for ln in lines if ln and not ln.startswith("#")])
    hits = sorted(glob.glob(spec, recursive=True))
    if not hits:
        raise ConfigError(f"no takes match {spec!r}")
    return _unique([Path(h).resolve() for h in hits if Path(h).is_file()])


def _unique(paths: list[Path]) -> list[Path]:
    return list(dict.fromkeys(paths))


def output_names(takes: list[Path]) -> list[str]:
    """A distinct output folder name per take: its stem, made unique with the parent folder when needed."""
    stems = [t.stem for t in takes]
    names = []
    for t, s in zip(takes, stems):
        names.append(s if stems.count(s) == 1 else f"{t.parent.name}_{s}")
    return names


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fingerprint(take: Path, options: BakeOptions) -> str:
    """What the outputs depend on: the take's bytes, the rig's bytes and the options."""
    h = hashlib.sha256()
    h.update(_sha256(take).encode())
    rig = Path(options.rig)
    h.update(_sha256(rig).encode() if rig.is_file() else options.rig.encode())
    h.update(json.dumps(asdict(options), sort_keys=True).encode())
    return h.hexdigest()


def is_done(job: BatchJob) -> bool:
    """The take's outputs exist and were made from these very inputs."""
    folder = Path(job.out_root) / job.name
    stamp = folder / STAMP
    if not stamp.is_file():
        return False
    try:
        info = json.loads(stamp.read_text())
    except (OSError, json.JSONDecodeError):
        return False
    opts = BakeOptions(**job.options)
    return info.get("fingerprint") == job.fingerprint and all((folder / n).is_file() for n in opts.outputs(job.name))


# ---------------------------------------------------------------- one take


def _child_setup():  # pragma: no cover - runs in the child
    """Linux: the bake dies with the batch, even on SIGKILL (no orphaned Blender)."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def bake_one(job: BatchJob | dict, *, register: Callable[[subprocess.Popen], None] | None = None) -> dict:
    """Bake one take into ``out_root/name`` through a temporary folder; returns a ``TakeResult`` dict.

    Runs on the batch's threads and on Dask workers alike.
    """
    if isinstance(job, dict):
        job = BatchJob(**job)
    out_root = Path(job.out_root)
    final = out_root / job.name
    tmp = out_root / f"{TMP_PREFIX}{job.name}-{os.getpid()}-{threading.get_ident()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    opts = BakeOptions(**job.options)
    # The interpreter and the package of *this* process: on a Dask worker, the worker's own installation.
    env = dict(os.environ)
    package_parent = str(PACKAGE_DIR.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, env.get("PYTHONPATH")) if p)
    started = time.perf_counter()
    cmd = [sys.executable, "-m", "kinect_retarget", *opts.bake_args(Path(job.take), tmp, job.name)]
    preexec = _child_setup if sys.platform.startswith("linux") else None
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            preexec_fn=preexec)
    if register is not None:
        register(proc)
    try:
        out, err = proc.communicate(timeout=job.timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        err = f"timed out after {job.timeout:.0f} s\n" + err
    seconds = time.perf_counter() - started
    result = TakeResult(take=job.take, name=job.name, status="ok", seconds=round(seconds, 3))
    if proc.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        result.status = "interrupted" if proc.returncode in (-signal.SIGTERM, -signal.SIGINT, 130) else "failed"
        result.error = lines[-1] if lines else f"bake exited with code {proc.returncode}"
        return asdict(result)
    missing = [n for n in opts.outputs(job.name) if not (tmp / n).is_file()]
    if missing:
        shutil.rmtree(tmp, ignore_errors=True)
        result.status, result.error = "failed", f"bake wrote no {', '.join(missing)}"
        return asdict(result)
    result.frames = _frames_from_outputs(tmp, job.name, Path(job.take))
    (tmp / STAMP).write_text(json.dumps({"fingerprint": job.fingerprint, "take": job.take,
                                         "frames": result.frames, "seconds": result.seconds}))
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return asdict(result)


def _frames_from_outputs(folder: Path, name: str, take: Path) -> int | None:
    dump = folder / f"{name}.npz"
    if dump.is_file():
        with np.load(dump, allow_pickle=False) as d:
            return int(len(d["time"]))
    try:
        return len(read_take(take).frames)
    except Exception:  # a count is nice to have; the bake itself succeeded
        return None


# ---------------------------------------------------------------- the batch


class Progress:
    """A one-line progress bar on stderr (plain lines when stderr is not a terminal)."""

    def __init__(self, total: int, *, stream=None):
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.started = time.perf_counter()

    def step(self, result: dict) -> None:
        self.done += 1
        self.failed += result["status"] == "failed"
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        elapsed = time.perf_counter() - self.started
        line = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} "
                f"{result['status']:>7} {result['name']}  ({self.failed} failed, {elapsed:.0f} s)")
        if self.tty:
            self.stream.write("\r" + line[:120].ljust(120))
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()


def plan(spec: str, out_dir: Path, options: BakeOptions, *, timeout: float = 3600.0) -> list[BatchJob]:
    takes = collect_takes(spec)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = []
    for take, name in zip(takes, output_names(takes)):
        fp = fingerprint(take, options) if take.is_file() else "missing"
        jobs.append(BatchJob(take=str(take), name=name, out_root=str(out_dir), options=asdict(options),
                             fingerprint=fp, timeout=timeout))
    return jobs


def clean_temporaries(out_dir: Path) -> None:
    """Remove what an interrupted run left in temporary folders."""
    for p in out_dir.glob(TMP_PREFIX + "*"):
        shutil.rmtree(p, ignore_errors=True)


def run_local(jobs: list[BatchJob], jobs_n: int, progress: Progress | None = None,
              results: list[dict] | None = None) -> list[dict]:
    """Bake on ``jobs_n`` concurrent Blender processes, appending to ``results`` as takes finish.

    Ctrl-C terminates the running bakes (their temporary folders are dropped) and
    keeps every finished take.
    """
    results = [] if results is None else results
    running: set[subprocess.Popen] = set()
    lock = threading.Lock()
    stop = threading.Event()

    def register(proc):
        with lock:
            running.add(proc)
            if stop.is_set():
                proc.terminate()

    def task(job: BatchJob) -> dict:
        if stop.is_set():
            return asdict(TakeResult(job.take, job.name, "interrupted", error="batch stopped"))
        return bake_one(job, register=register)

    pool = ThreadPoolExecutor(max_workers=max(1, jobs_n))
    futures = {pool.submit(task, j): j for j in jobs}
    try:
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=0.5, return_when=FIRST_COMPLETED)
            for f in done:
                results.append(f.result())
                if progress:
                    progress.step(results[-1])
    except KeyboardInterrupt:
        stop.set()
        with lock:
            for proc in running:
                if proc.poll() is None:
                    proc.terminate()
        for f in futures:
            f.cancel()
        pool.shutdown(wait=True)
        raise
    pool.shutdown(wait=True)
    return results


def run_dask(jobs: list[BatchJob], address: str, progress: Progress | None = None,
             results: list[dict] | None = None) -> list[dict]:
    """Submit every take to an existing Dask distributed scheduler (``tcp://HOST:PORT``)."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs the 'distributed' package (pip install distributed)") from None
    results = [] if results is None else results
    with Client(address, timeout="20s") as client:
        futures = [client.submit(bake_one, asdict(j), key=f"bake-{j.name}-{j.fingerprint[:12]}", pure=False)
                   for j in jobs]
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as e:  # a worker that died: that take fails, the rest go on
                job = jobs[futures.index(fut)]
                res = asdict(TakeResult(job.take, job.name, "failed", error=f"worker error: {e}"))
            results.append(res)
            if progress:
                progress.step(res)
    return results


def write_summary(out_dir: Path, results: Iterable[dict]) -> tuple[Path, Path]:
    """``summary.json`` and ``summary.csv`` (take, frames, seconds, status, error), written atomically."""
    rows = sorted(results, key=lambda r: r["name"])
    js, cs = out_dir / "summary.json", out_dir / "summary.csv"
    tmp = js.with_suffix(".json.part")
    tmp.write_text(json.dumps({"takes": rows, "counts": _counts(rows)}, indent=2))
    os.replace(tmp, js)
    tmp = cs.with_suffix(".csv.part")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["take", "frames", "seconds", "status", "error"])
        for r in rows:
            w.writerow([r["take"], "" if r["frames"] is None else r["frames"], r["seconds"], r["status"], r["error"]])
    os.replace(tmp, cs)
    return js, cs


def _counts(rows: list[dict]) -> dict:
    out: dict[str, int] = {}
    for r in rows:
        out[r["status"]] = out.get(r["status"], 0) + 1
    return out


def run_batch(spec: str, out_dir: Path, options: BakeOptions, *, jobs: int | None = None,
              scheduler: str | None = None, progress: bool = True, timeout: float = 3600.0) -> list[dict]:
    """Plan, skip what is done, bake the rest, write the summary; returns every take's result."""
    out_dir = Path(out_dir)
    todo = plan(spec, out_dir, options, timeout=timeout)
    clean_temporaries(out_dir)
    results, pending = [], []
    for j in todo:
        if not Path(j.take).is_file():
            results.append(asdict(TakeResult(j.take, j.name, "failed", error="take file not found")))
        elif is_done(j):
            stamp = json.loads((out_dir / j.name / STAMP).read_text())
            results.append(asdict(TakeResult(j.take, j.name, "skipped", frames=stamp.get("frames"))))
        else:
            pending.append(j)
    bar = Progress(len(pending)) if progress and pending else None
    try:
        if scheduler:
            run_dask(pending, scheduler, bar, results)
        else:
            run_local(pending, jobs or os.cpu_count() or 1, bar, results)
    except KeyboardInterrupt:
        finished = {r["name"] for r in results}
        for j in pending:
            if j.name not in finished:
                done = is_done(j)
                results.append(asdict(TakeResult(j.take, j.name, "ok" if done else "interrupted",
                                                 error="" if done else "batch interrupted")))
        clean_temporaries(out_dir)
        write_summary(out_dir, results)
        raise
    write_summary(out_dir, results)
    return results
