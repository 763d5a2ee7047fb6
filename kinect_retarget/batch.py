"""Batch baking: many takes through the ``bake`` command's code on persistent headless Blenders, locally or on Dask.

By default each worker is a persistent Blender (``batch_worker``): it starts
bpy once, loads the rig once, and bakes take after take, reopening the rig's
pristine file between takes so take N+1 cannot see take N. ``--process-per-take``
runs a fresh ``bake`` process per take instead (the comparison the benchmark
makes). A take that crashes or hangs its worker fails alone: the worker is
killed (a hang, past the take's time limit scaled by its frame count) and a
new one starts for the next take. A worker is also recycled after a number of
takes or past a memory cap.

Each take's outputs go to ``OUT/<name>/``; they are written into a temporary
folder named after the run first and renamed into place when complete, so an
interrupted batch never leaves half-written output. A take whose outputs exist
and whose inputs (take, rig, options) did not change is skipped, so running an
interrupted batch again finishes only the remaining takes. One run at a time
owns an output folder (``.batch.lock``); manifest entries must lie under a root
folder (the manifest's own folder, or ``--root``), on the Dask workers too.

Dask tasks are plain data and standard-library callables
(``operator.call(pkgutil.resolve_name("kinect_retarget.dask_task:run_take"), job)``),
so a scheduler without this package can run them; only the workers need it.

No bpy here: this module runs in the command-line process and on Dask workers.
"""

from __future__ import annotations

import atexit
import csv
import ctypes
import glob
import hashlib
import json
import operator
import os
import pkgutil
import queue
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .errors import ConfigError
from .io import jsonsafe, read_take
from .reader.client import PACKAGE_DIR

STAMP = ".batch.json"
TMP_PREFIX = ".tmp-"
LOCK_NAME = ".batch.lock"
BAKE_FLAGS = ("no_filter", "no_ik", "no_root", "no_compress")
DASK_TASK = "kinect_retarget.dask_task:run_take"


@dataclass
class BakeOptions:
    """The ``bake`` options every take of a batch shares (docs/DESIGN.md#command-line)."""

    rig: str
    armature: str | None = None
    preset: str = "auto"
    no_filter: bool = False
    no_ik: bool = False
    no_root: bool = False
    no_compress: bool = False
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
class Limits:
    """How long a take may run and when a persistent worker is replaced (``batch --help``)."""

    timeout: float = 120.0  # seconds every take may take, plus…
    timeout_per_frame: float = 0.1  # …this much per frame of the take
    recycle_after: int = 500  # takes one worker bakes before a fresh one replaces it
    memory_mb: float = 4096.0  # a worker above this resident memory after a take is replaced
    start_timeout: float = 300.0  # seconds a worker may take to start Blender and load the rig

    def take_limit(self, frames: int | None) -> float:
        return self.timeout + self.timeout_per_frame * (frames or 0)


@dataclass
class TakeResult:
    """One row of the summary table."""

    take: str
    name: str
    status: str  # "ok", "skipped", "failed", "interrupted"
    frames: int | None = None
    seconds: float = 0.0
    error: str = ""
    worker: int | None = None  # the pid of the Blender that baked it
    rss_mb: float | None = None  # that Blender's resident memory after the take


@dataclass
class BatchJob:
    """Everything a worker needs to bake one take; plain data so it travels to Dask workers."""

    take: str
    name: str
    out_root: str
    options: dict
    fingerprint: str
    run_id: str = "run"
    root: str | None = None  # the take must lie under this folder (checked again where it is baked)
    persistent: bool = True
    limits: dict = field(default_factory=lambda: asdict(Limits()))


# ---------------------------------------------------------------- inputs


def _inside(path: Path, root: Path) -> bool:
    return path == root or root in path.parents


def collect_takes(spec: str, root: str | os.PathLike | None = None) -> list[Path]:
    """Takes named by a manifest JSON (docs/DESIGN.md#action-classifier layout: a list of ``{"file": …}``), a text list or a glob.

    A manifest's entries must resolve (symbolic links followed) to files under
    ``root``: the manifest's own folder unless ``root`` is given. A glob is
    checked against ``root`` only when one is given.
    """
    p = Path(spec)
    if p.is_file() and p.suffix.lower() in (".json", ".txt"):
        base = p.parent
        top = Path(root).resolve() if root is not None else base.resolve()
        if p.suffix.lower() == ".json":
            try:
                entries = jsonsafe.loads(p.read_bytes())
            except jsonsafe.JSONRejected as e:  # invalid, nested too deeply, absurd numbers
                raise ConfigError(f"{p}: not a JSON manifest ({e})") from None
            if not isinstance(entries, list):
                raise ConfigError(f"{p}: a manifest is a JSON list of {{'file': …}} entries")
            files = []
            for i, e in enumerate(entries):
                f = e.get("file") if isinstance(e, dict) else e if isinstance(e, str) else None
                if not isinstance(f, str):
                    raise ConfigError(f"{p}: entry {i} has no 'file'")
                files.append((i, f))
        else:
            lines = [ln.strip() for ln in p.read_text().splitlines()]
            files = [(i, ln) for i, ln in enumerate(lines) if ln and not ln.startswith("#")]
        takes = []
        for i, f in files:
            take = (base / f).resolve()
            if not _inside(take, top):
                raise ConfigError(f"{p}: entry {i} ({f!r}) is outside {top}; a manifest may name takes only "
                                  f"under its own folder, or under the folder given with --root")
            takes.append(take)
        return _unique(takes)
    hits = sorted(glob.glob(spec, recursive=True))
    if not hits:
        raise ConfigError(f"no takes match {spec!r}")
    takes = _unique([Path(h).resolve() for h in hits if Path(h).is_file()])
    if root is not None:
        top = Path(root).resolve()
        outside = [t for t in takes if not _inside(t, top)]
        if outside:
            raise ConfigError(f"{outside[0]} is outside --root {top}")
    return takes


def _unique(paths: list[Path]) -> list[Path]:
    return list(dict.fromkeys(paths))


def output_names(takes: list[Path]) -> list[str]:
    """A distinct output folder name per take: its stem, made unique with the parent folder when needed."""
    stems = [t.stem for t in takes]
    names = []
    for t, s in zip(takes, stems):
        names.append(s if stems.count(s) == 1 else f"{t.parent.name}_{s}")
    return names


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def fingerprint(take: Path, options: BakeOptions, shared: bytes | None = None) -> str:
    """What the outputs depend on: the take's bytes, the rig's bytes and the options.

    ``shared``: ``shared_fingerprint(options)``, worked out once for every take of a batch."""
    h = hashlib.sha256()
    h.update(file_sha256(take).encode())
    h.update(shared_fingerprint(options) if shared is None else shared)
    return h.hexdigest()


def shared_fingerprint(options: BakeOptions) -> bytes:
    """The part of every take's fingerprint the takes share: the rig's bytes and the options."""
    rig = Path(options.rig)
    return ((file_sha256(rig).encode() if rig.is_file() else options.rig.encode())
            + json.dumps(asdict(options), sort_keys=True).encode())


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


def _check_job(job: BatchJob) -> None:
    """Where the job is baked (a Dask worker too): the take under its root, the output name one plain folder."""
    if job.root is not None and not _inside(Path(job.take).resolve(), Path(job.root).resolve()):
        raise ConfigError(f"{job.take} is outside the batch's root {job.root}")
    if not job.name or job.name in (".", "..") or any(c in job.name for c in "/\\") or job.name.startswith("."):
        raise ConfigError(f"{job.name!r} is not a plain output folder name")


# ---------------------------------------------------------------- one output folder, one run


class OutputLock:
    """``OUT/.batch.lock``: held (an OS file lock, released even on SIGKILL) by the one run using OUT."""

    def __init__(self, out_dir: Path):
        self.path = Path(out_dir) / LOCK_NAME
        self.fh = None

    def acquire(self) -> "OutputLock":
        fh = open(self.path, "a+")
        try:
            _lock_file(fh)
        except OSError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            raise ConfigError(f"{self.path.parent} is in use by another batch run ({holder}); wait for it to "
                              f"finish, or give another --out") from None
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {_hostname()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        fh.flush()
        self.fh = fh
        return self

    def release(self) -> None:
        if self.fh is not None:
            _unlock_file(self.fh)
            self.fh.close()
            self.fh = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


def _lock_file(fh) -> None:
    try:
        import fcntl
    except ImportError:  # Windows
        import msvcrt

        fh.seek(0)
        msvcrt.locking(fh.fileno(), msvcrt.LK_NBLCK, 1)
        return
    fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)


def _unlock_file(fh) -> None:
    try:
        import fcntl
    except ImportError:
        import msvcrt

        fh.seek(0)
        msvcrt.locking(fh.fileno(), msvcrt.LK_UNLCK, 1)
        return
    fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _hostname() -> str:
    return socket.gethostname()


def new_run_id() -> str:
    return f"{os.getpid():x}{secrets.token_hex(3)}"


def _tmp_folder(job: BatchJob) -> Path:
    return Path(job.out_root) / f"{TMP_PREFIX}{job.run_id}-{job.name}-{secrets.token_hex(2)}"


def clean_temporaries(out_dir: Path, run_id: str | None = None) -> None:
    """Remove temporary folders: every one (the caller holds the folder's lock), or only ``run_id``'s."""
    pattern = TMP_PREFIX + (f"{run_id}-*" if run_id else "*")
    for p in Path(out_dir).glob(pattern):
        shutil.rmtree(p, ignore_errors=True)


# ---------------------------------------------------------------- one take


def _child_setup():  # pragma: no cover - runs in the child
    """Linux: the bake dies with the batch, even on SIGKILL (no orphaned Blender)."""
    try:
        ctypes.CDLL("libc.so.6").prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


# PR_SET_PDEATHSIG fires when the *thread* that started the child ends: start every Blender from one
# thread that lives as long as this process (Dask recycles its task threads).
_SPAWNER = ThreadPoolExecutor(max_workers=1, thread_name_prefix="kr-spawn")


BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
"""Set to 1 for every Blender a batch starts (unless already set): a bake's numpy work is on arrays of a few
joints or bones per frame, which BLAS threads do not speed up but spin on (docs/BENCHMARKS.md, "Batch")."""


def _spawn(cmd: list[str], **kw) -> subprocess.Popen:
    env = dict(os.environ)
    # The interpreter and the package of *this* process: on a Dask worker, the worker's own installation.
    package_parent = str(PACKAGE_DIR.parent)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_parent, env.get("PYTHONPATH")) if p)
    for var in BLAS_THREADS:
        env.setdefault(var, "1")
    preexec = _child_setup if sys.platform.startswith("linux") else None
    return _SPAWNER.submit(subprocess.Popen, cmd, env=env, preexec_fn=preexec, text=True, **kw).result()


def _finish(job: BatchJob, tmp: Path, result: TakeResult, frames: int | None = None) -> dict:
    """Check the bake wrote everything, stamp it and rename the temporary folder into place."""
    opts = BakeOptions(**job.options)
    missing = [n for n in opts.outputs(job.name) if not (tmp / n).is_file()]
    if missing:
        shutil.rmtree(tmp, ignore_errors=True)
        result.status, result.error = "failed", f"bake wrote no {', '.join(missing)}"
        return asdict(result)
    result.frames = frames if frames is not None else _frames_from_outputs(tmp, job.name, Path(job.take))
    (tmp / STAMP).write_text(json.dumps({"fingerprint": job.fingerprint, "take": job.take,
                                         "frames": result.frames, "seconds": result.seconds}))
    final = Path(job.out_root) / job.name
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return asdict(result)


def _count_frames(take: str) -> int | None:
    try:
        return len(read_take(take).frames)
    except Exception:  # the bake reports what is wrong with the take
        return None


def bake_one(job: BatchJob | dict, *, register: Callable[[subprocess.Popen], None] | None = None) -> dict:
    """Bake one take with its own ``bake`` process into ``out_root/name`` through a temporary folder.

    ``--process-per-take``; returns a ``TakeResult`` dict. Runs on the batch's threads and on Dask workers alike.
    """
    if isinstance(job, dict):
        job = BatchJob(**job)
    _check_job(job)
    limits = Limits(**job.limits)
    tmp = _tmp_folder(job)
    tmp.mkdir(parents=True)
    opts = BakeOptions(**job.options)
    limit = limits.take_limit(_count_frames(job.take))
    started = time.perf_counter()
    cmd = [sys.executable, "-m", "kinect_retarget", *opts.bake_args(Path(job.take), tmp, job.name)]
    proc = _spawn(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    if register is not None:
        register(proc)
    try:
        out, err = proc.communicate(timeout=limit)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        err = err + f"\ntimed out after {limit:.0f} s"
    seconds = time.perf_counter() - started
    result = TakeResult(take=job.take, name=job.name, status="ok", seconds=round(seconds, 3), worker=proc.pid)
    if proc.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        lines = [ln for ln in err.strip().splitlines() if ln.strip()]
        result.status = "interrupted" if proc.returncode in (-signal.SIGTERM, -signal.SIGINT, 130) else "failed"
        result.error = lines[-1] if lines else f"bake exited with code {proc.returncode}"
        return asdict(result)
    return _finish(job, tmp, result)


def _frames_from_outputs(folder: Path, name: str, take: Path) -> int | None:
    dump = folder / f"{name}.npz"
    if dump.is_file():
        with np.load(dump, allow_pickle=False) as d:
            return int(len(d["time"]))
    return _count_frames(str(take))


class WorkerLost(Exception):
    """The persistent Blender ended or was killed during a take (the message says how)."""


class BlenderWorker:
    """The batch's end of one persistent Blender (``batch_worker``): start it, send it takes, replace it.

    JSON lines both ways; a reader thread per pipe, so a silent or dying worker
    never blocks the batch, and ``bake`` waits with a time limit.
    """

    def __init__(self, rig: str, limits: Limits | None = None):
        self.rig = str(rig)
        self.limits = limits or Limits()
        self.proc: subprocess.Popen | None = None
        self._launched: float | None = None  # when a Blender was launched whose "ready" is still to be read
        self.takes = 0
        self.rss_mb = 0.0
        self.peak_rss_mb = 0.0
        self.killed_on_purpose = False
        self._answers: queue.Queue = queue.Queue()
        self._stderr: deque[str] = deque(maxlen=40)
        self._ids = 0

    @property
    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def launch(self) -> "BlenderWorker":
        """Start the Blender and return at once: it imports bpy and loads the rig while the caller goes on
        (``run_batch`` plans the batch meanwhile); the first take, or ``start``, waits for it."""
        self.stop()
        self.takes, self.killed_on_purpose = 0, False
        self._answers = queue.Queue()
        self._stderr = deque(maxlen=40)
        self.proc = _spawn([sys.executable, "-m", "kinect_retarget.batch_worker", "--rig", self.rig],
                           stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, bufsize=1)
        self._launched = time.monotonic()
        threading.Thread(target=self._read_answers, args=(self.proc, self._answers), daemon=True).start()
        threading.Thread(target=self._read_stderr, args=(self.proc, self._stderr), daemon=True).start()
        return self

    def start(self) -> None:
        """Launch the Blender unless it was, and wait (``Limits.start_timeout`` from its launch) until it is ready."""
        if self._launched is None:
            self.launch()
        waited, self._launched = time.monotonic() - self._launched, None
        msg = self._next(self.limits.start_timeout - waited, "start Blender and load the rig")
        if msg.get("event") != "ready":
            self.stop()
            raise WorkerLost(msg.get("error") or f"the Blender worker did not start ({msg})")
        self.rss_mb = self.peak_rss_mb = max(self.peak_rss_mb, float(msg.get("rss_mb") or 0.0))

    @staticmethod
    def _read_answers(proc, answers: queue.Queue) -> None:
        for line in proc.stdout:
            try:
                answers.put(json.loads(line))
            except ValueError:
                continue  # not an answer: the worker writes only JSON here
        answers.put(None)

    @staticmethod
    def _read_stderr(proc, lines: deque) -> None:
        for line in proc.stderr:
            if line.strip():
                lines.append(line.rstrip())

    def _next(self, timeout: float, doing: str) -> dict:
        try:
            msg = self._answers.get(timeout=max(0.0, timeout))
        except queue.Empty:
            self.kill()
            raise WorkerLost(f"timed out: no answer within {timeout:.0f} s to {doing}; the worker was restarted")
        if msg is None:
            raise WorkerLost(self._death())
        return msg

    def _death(self) -> str:
        try:
            code = self.proc.wait(timeout=30) if self.proc is not None else None
        except subprocess.TimeoutExpired:  # it closed its answers but lives on: end it
            self.kill()
            code = self.proc.returncode
        if code is not None and code < 0:
            try:
                how = f"killed by {signal.Signals(-code).name}"
            except ValueError:
                how = f"killed by signal {-code}"
        else:
            how = f"exited with code {code}"
        last = next((ln for ln in reversed(self._stderr) if not ln.startswith(("Read blend", "Info:"))), "")
        return f"the Blender worker {how} while baking this take" + (f" ({last})" if last else "")

    def bake(self, job: BatchJob, tmp: Path) -> dict:
        """Send one take; the worker's ``done`` answer. ``WorkerLost`` when it dies or passes the take's limit."""
        return self.ask({"take": job.take, "out_dir": str(tmp), "name": job.name, "options": job.options})

    def ask(self, fields: dict) -> dict:
        """Send one request (``fields`` and a fresh id: a bake, or ``kind`` and its fields, see
        ``batch_worker``); the worker's ``done`` answer. ``WorkerLost`` when it dies or passes the take's limit."""
        if self._launched is not None or not self.alive:
            self.start()
        self._ids += 1
        request = {"id": self._ids, **fields}
        started = time.monotonic()
        try:
            self.proc.stdin.write(json.dumps(request) + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError):
            raise WorkerLost(self._death()) from None
        frames = None
        while True:
            limit = self.limits.take_limit(frames)
            doing = f"bake this take ({frames} frames)" if frames is not None else "read this take"
            msg = self._next(started + limit - time.monotonic(), doing)
            if msg.get("id") != self._ids:
                continue
            if msg.get("event") == "started":
                frames = int(msg.get("frames") or 0)
                continue
            self.takes += 1
            self.rss_mb = float(msg.get("rss_mb") or 0.0)
            self.peak_rss_mb = max(self.peak_rss_mb, self.rss_mb)
            return msg

    def worn_out(self) -> bool:
        return self.takes >= self.limits.recycle_after or self.rss_mb > self.limits.memory_mb

    def kill(self) -> None:
        if self.alive:
            self.killed_on_purpose = True
            self.proc.kill()
            self.proc.wait(timeout=30)

    def stop(self) -> None:
        """Close its input (the worker finishes and exits); kill it if it does not within 10 s, or at once if it
        was launched and never asked anything."""
        if self.proc is None:
            return
        if self._launched is not None:
            self.kill()
        if self.proc.poll() is None:
            try:
                self.proc.stdin.close()
            except OSError:
                pass
            if not _exits_within(self.proc, 10.0):
                self.kill()
        for pipe in (self.proc.stdin, self.proc.stdout, self.proc.stderr):
            try:
                pipe.close()
            except (OSError, ValueError):
                pass
        self.proc, self._launched = None, None


def _exits_within(proc: subprocess.Popen, seconds: float) -> bool:
    """Whether ``proc`` ends within ``seconds``. The wait blocks in a helper thread: ``Popen.wait`` with a timeout
    polls, sleeping up to 50 ms between looks, and a batch's end waited out about 20 ms of that for a worker
    that exits in a few."""
    waiter = threading.Thread(target=proc.wait, daemon=True)
    waiter.start()
    waiter.join(seconds)
    return proc.returncode is not None


def stop_all(workers: Iterable[BlenderWorker]) -> None:
    """Stop every worker, closing all their inputs first so that they end together, not one after another."""
    workers = list(workers)
    for w in workers:
        if w.proc is not None and w._launched is None and w.proc.poll() is None:
            try:
                w.proc.stdin.close()
            except OSError:
                pass
    for w in workers:
        w.stop()


def bake_persistent(job: BatchJob | dict, worker: BlenderWorker, *,
                    stopping: Callable[[], bool] = lambda: False) -> dict:
    """Bake one take on a persistent Blender into ``out_root/name`` through a temporary folder."""
    if isinstance(job, dict):
        job = BatchJob(**job)
    _check_job(job)
    worker.limits = Limits(**job.limits)
    tmp = _tmp_folder(job)
    tmp.mkdir(parents=True)
    started = time.perf_counter()
    result = TakeResult(take=job.take, name=job.name, status="ok")
    try:
        reply = worker.bake(job, tmp)
    except WorkerLost as e:
        shutil.rmtree(tmp, ignore_errors=True)
        result.seconds = round(time.perf_counter() - started, 3)
        result.status, result.error = ("interrupted", "batch stopped") if stopping() else ("failed", str(e))
        result.worker = worker.pid
        worker.stop()  # the next take starts a fresh one
        return asdict(result)
    result.seconds = round(time.perf_counter() - started, 3)
    result.worker, result.rss_mb = worker.pid, worker.rss_mb
    if worker.worn_out():
        worker.stop()
    if not reply.get("ok"):
        shutil.rmtree(tmp, ignore_errors=True)
        result.status, result.error = "failed", reply.get("error") or "the bake failed"
        return asdict(result)
    return _finish(job, tmp, result, frames=reply.get("frames"))


# ---------------------------------------------------------------- on a Dask worker

_DASK_LOCK = threading.Lock()
_DASK_IDLE: dict[str, list[BlenderWorker]] = {}


def dask_bake(job: dict) -> dict:
    """One take on this Dask worker: an idle loaded Blender for the job's rig, or a new one."""
    job = BatchJob(**job)
    if not job.persistent:
        return bake_one(job)
    rig = job.options["rig"]
    with _DASK_LOCK:
        idle = _DASK_IDLE.setdefault(rig, [])
        worker = idle.pop() if idle else BlenderWorker(rig, Limits(**job.limits))
    try:
        return bake_persistent(job, worker)
    finally:
        with _DASK_LOCK:
            _DASK_IDLE[rig].append(worker)


@atexit.register
def _stop_dask_workers() -> None:
    with _DASK_LOCK:
        for workers in _DASK_IDLE.values():
            for w in workers:
                w.stop()
        _DASK_IDLE.clear()


# ---------------------------------------------------------------- the batch


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m}:{s:02d}"


class Progress:
    """Takes done/total, takes per second, time left and failures: one live line on a terminal, else lines."""

    def __init__(self, total: int, *, stream=None, every: float = 5.0, quiet: bool = False):
        self.total, self.done, self.failed, self.quiet = total, 0, 0, quiet
        self.stream = stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.started = time.perf_counter()
        self.every, self._last = every, -1e9

    def note(self, text: str) -> None:
        if self.quiet:
            return
        self.stream.write(text + "\n")
        self.stream.flush()

    def figures(self) -> dict:
        elapsed = time.perf_counter() - self.started
        rate = self.done / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else None
        return {"done": self.done, "total": self.total, "failed": self.failed, "wall_seconds": round(elapsed, 2),
                "takes_per_second": round(rate, 3), "seconds_left": None if left is None else round(left, 1)}

    def line(self, result: dict | None = None) -> str:
        f = self.figures()
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        left = "?" if f["seconds_left"] is None else _clock(f["seconds_left"])
        text = (f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}  {f['takes_per_second']:.2f} "
                f"takes/s  {left} left  {self.failed} failed")
        if result is not None:
            text += f"  last: {result['name']} {result['status']}"
        return text

    def step(self, result: dict) -> None:
        self.done += 1
        self.failed += result["status"] == "failed"
        now = time.perf_counter()
        if self.quiet:
            return
        if self.tty:
            self.stream.write("\r" + self.line(result)[:120].ljust(120))
            if self.done == self.total:
                self.stream.write("\n")
        elif result["status"] == "failed" or self.done == self.total or now - self._last >= self.every:
            self._last = now
            self.stream.write(self.line(result) + (f"  ({result['error']})" if result["error"] else "") + "\n")
        self.stream.flush()


def plan(spec: str, out_dir: Path, options: BakeOptions, *, limits: Limits | None = None,
         root: str | os.PathLike | None = None, persistent: bool = True, run_id: str = "run") -> list[BatchJob]:
    takes = collect_takes(spec, root)
    p = Path(spec)
    if root is None and p.is_file() and p.suffix.lower() in (".json", ".txt"):
        root = p.parent
    limits = limits or Limits()
    out_dir.mkdir(parents=True, exist_ok=True)
    # Worked out once, not per take: the rig's hash, the options and limits as dicts, the folders.
    shared = shared_fingerprint(options)
    opts, lims = asdict(options), asdict(limits)
    out_root, top = str(out_dir.resolve()), None if root is None else str(Path(root).resolve())
    jobs = []
    for take, name in zip(takes, output_names(takes)):
        fp = fingerprint(take, options, shared) if take.is_file() else "missing"
        jobs.append(BatchJob(take=str(take), name=name, out_root=out_root, options=dict(opts), fingerprint=fp,
                             run_id=run_id, root=top, persistent=persistent, limits=dict(lims)))
    return jobs


def run_local(jobs: list[BatchJob], jobs_n: int, progress: Progress | None = None,
              results: list[dict] | None = None, launched: list[BlenderWorker] | None = None) -> list[dict]:
    """Bake on ``jobs_n`` concurrent Blenders (persistent, or one per take), appending to ``results``.

    ``launched``: persistent workers already started (``BlenderWorker.launch``), used before any new one;
    every worker is stopped on return. Ctrl-C stops the running bakes (their temporary folders are dropped)
    and keeps every finished take.
    """
    results = [] if results is None else results
    running: set[subprocess.Popen] = set()
    spare: list[BlenderWorker] = list(launched or [])
    workers: list[BlenderWorker] = list(spare)
    lock = threading.Lock()
    stop = threading.Event()
    mine = threading.local()

    def register(proc):
        with lock:
            running.add(proc)
            if stop.is_set():
                proc.terminate()

    def task(job: BatchJob) -> dict:
        if stop.is_set():
            return asdict(TakeResult(job.take, job.name, "interrupted", error="batch stopped"))
        if not job.persistent:
            return bake_one(job, register=register)
        worker = getattr(mine, "worker", None)
        if worker is None:
            with lock:
                worker = spare.pop() if spare else None
                if worker is None:
                    worker = BlenderWorker(job.options["rig"], Limits(**job.limits))
                    workers.append(worker)
            mine.worker = worker
        return bake_persistent(job, worker, stopping=stop.is_set)

    pool = ThreadPoolExecutor(max_workers=max(1, jobs_n), thread_name_prefix="kr-batch")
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
            for w in workers:
                w.kill()
        for f in futures:
            f.cancel()
        pool.shutdown(wait=True)
        raise
    finally:
        stop_all(workers)
    pool.shutdown(wait=True)
    return results


def run_dask(jobs: list[BatchJob], address: str, progress: Progress | None = None,
             results: list[dict] | None = None, info: dict | None = None) -> list[dict]:
    """Submit every take to an existing Dask distributed scheduler (``tcp://HOST:PORT``).

    Each task is ``operator.call(pkgutil.resolve_name(DASK_TASK), job)`` with
    ``job`` a dict of plain values: the scheduler unpickles only standard-library
    names, so it needs nothing of this project; the workers import it.
    """
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise ConfigError("--scheduler needs the 'distributed' package (pip install distributed)") from None
    results = [] if results is None else results
    with Client(address, timeout="20s") as client:
        link = client.dashboard_link
        if info is not None:
            info["dashboard"] = link
            info["scheduler"] = address
        if progress:
            progress.note(f"Dask scheduler {address}; dashboard {link}")
        graph = {f"bake-{j.name}-{j.fingerprint[:12]}-{j.run_id}": (operator.call, (pkgutil.resolve_name, DASK_TASK),
                                                                     asdict(j))
                 for j in jobs}
        keys = list(graph)
        futures = client.get(graph, keys, sync=False)
        job_of = {f.key: j for f, j in zip(futures, jobs)}
        for fut in as_completed(futures):
            try:
                res = fut.result()
            except Exception as e:  # a worker that died: that take fails, the rest go on
                job = job_of[fut.key]
                res = asdict(TakeResult(job.take, job.name, "failed", error=f"worker error: {e}"))
            results.append(res)
            if progress:
                progress.step(res)
    return results


def write_summary(out_dir: Path, results: Iterable[dict], extra: dict | None = None) -> tuple[Path, Path]:
    """``summary.json`` and ``summary.csv`` (take, frames, seconds, status, error), written atomically."""
    rows = sorted(results, key=lambda r: r["name"])
    js, cs = out_dir / "summary.json", out_dir / "summary.csv"
    tmp = js.with_suffix(".json.part")
    tmp.write_text(json.dumps({"takes": rows, "counts": _counts(rows), **(extra or {})}, indent=2))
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
              scheduler: str | None = None, progress: bool = True, limits: Limits | None = None,
              root: str | os.PathLike | None = None, persistent: bool = True,
              stream=None) -> list[dict]:
    """Plan, skip what is done, bake the rest, write the summary; returns every take's result."""
    out_dir = Path(out_dir)
    run_id = new_run_id()
    jobs_n = jobs or os.cpu_count() or 1
    # The local workers start first: Blender imports and loads the rig while the takes are planned and checked.
    local = persistent and not scheduler
    launched = [BlenderWorker(options.rig, limits).launch() for _ in range(jobs_n)] if local else []
    try:
        return _run_batch(spec, out_dir, options, run_id, jobs_n, launched, scheduler=scheduler, progress=progress,
                          limits=limits, root=root, persistent=persistent, stream=stream)
    finally:
        stop_all(launched)


def _run_batch(spec: str, out_dir: Path, options: BakeOptions, run_id: str, jobs_n: int,
               launched: list[BlenderWorker], *, scheduler, progress, limits, root, persistent, stream) -> list[dict]:
    todo = plan(spec, out_dir, options, limits=limits, root=root, persistent=persistent, run_id=run_id)
    with OutputLock(out_dir):
        clean_temporaries(out_dir)  # no other live run can own them: we hold the folder's lock
        results, pending = [], []
        for j in todo:
            if not Path(j.take).is_file():
                results.append(asdict(TakeResult(j.take, j.name, "failed", error="take file not found")))
            elif is_done(j):
                stamp = json.loads((out_dir / j.name / STAMP).read_text())
                results.append(asdict(TakeResult(j.take, j.name, "skipped", frames=stamp.get("frames"))))
            else:
                pending.append(j)
        bar = Progress(len(pending), stream=stream, quiet=not progress)
        info: dict = {"mode": "persistent" if persistent else "process per take"}
        try:
            if scheduler:
                run_dask(pending, scheduler, bar, results, info)
            else:
                info["jobs"] = jobs_n
                for surplus in launched[len(pending):]:  # fewer takes to bake than workers
                    surplus.stop()
                run_local(pending, jobs_n, bar, results, launched[:len(pending)])
        except KeyboardInterrupt:
            finished = {r["name"] for r in results}
            for j in pending:
                if j.name not in finished:
                    done = is_done(j)
                    results.append(asdict(TakeResult(j.take, j.name, "ok" if done else "interrupted",
                                                     error="" if done else "batch interrupted")))
            clean_temporaries(out_dir, run_id)
            write_summary(out_dir, results, {"run": _run_figures(bar, results, info)})
            raise
        clean_temporaries(out_dir, run_id)
        write_summary(out_dir, results, {"run": _run_figures(bar, results, info)})
    return results


def _run_figures(bar: Progress, results: list[dict], info: dict) -> dict:
    baked = [r for r in results if r["status"] in ("ok", "failed")]
    rss = [r["rss_mb"] for r in results if r.get("rss_mb")]
    return {**info, **bar.figures(), "baked": len(baked),
            "worker_peak_rss_mb": max(rss) if rss else None,
            "workers": len({r["worker"] for r in results if r.get("worker")})}
