"""Running the rows of the ``root_bounds`` table (``cli/eval_root.py``): in parallel, in persistent Blenders,
cached.

``bounds_rows`` scores every rig × take of the table (``eval_root.runs_on``) with ``eval_root.score_row``
in ``JOBS`` persistent Blender workers (``batch_worker``'s ``root_row`` requests through
``batch.BlenderWorker``: one rig loaded once for a chunk of its takes, the scene reset between takes by
reopening the rig's file). Every scored row is cached under ``out/eval/root_rows/`` (``RowCache``), keyed
by the rig file's hash, the take's (and its truth's) and a hash of the code the figures come from
(``ROW_CODE``: not this file), so a re-run bakes only what changed and an interrupted run resumes.
"""

from __future__ import annotations

import hashlib
import json
import os
import queue
import threading
import time
from pathlib import Path
from typing import Callable

from ..batch import BlenderWorker, Limits, WorkerLost, file_sha256
from ..errors import ConfigError
from . import eval_root, from_checkout
from .eval import EvalContext, SectionResult, register_section
from .eval_root import (BULK_TAKES, LONG_TAKE_FRAMES, NOT_RUN, SIM_PREFIX, _cell, _error, read_take, runs_on,
                        score_row, truth_take_path)

ROW_CODE = ("core", "io", "presets", "blender/rig", "blender/takes", "evaluation/root_faults.py", "errors.py",
            "cli/eval_root.py", "cli/eval_faults.py")
"""The package's files a row's figures depend on (``RowCache.key``): the pipeline, readers, presets, the bake,
the scoring. A change anywhere else (this runner, the worker's loop, the UI, other sections) keeps the
cached rows."""
JOBS = 2
"""Workers baking rows in parallel (``batch_worker``, one persistent Blender each)."""
CHUNK = 20
"""Takes a worker scores on one rig before the rig's next takes go back in the queue (so both workers share
the last rig's takes)."""
ROW_LIMITS = dict(timeout=1200.0, timeout_per_frame=2.0, start_timeout=600.0)
"""``batch.Limits`` of one row: two bakes (four with a truth), the long BVH clips minutes each when loaded."""


def code_hash() -> str:
    """Hash of ``ROW_CODE`` (every file under those folders, by path and bytes) and the Blender version."""
    import bpy

    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256(bpy.app.version_string.encode())
    for item in ROW_CODE:
        base = package / item
        files = sorted(p for p in base.rglob("*") if p.is_file() and "__pycache__" not in p.parts) \
            if base.is_dir() else [base]
        for path in files:
            digest.update(str(path.relative_to(package)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


class RowCache:
    """Rows already scored, one JSON file each under ``folder``, keyed by ``row_key``: a re-run bakes only the
    rows whose rig, take or code changed, and an interrupted run resumes where it stopped."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.code = code_hash()
        self._files: dict[Path, str] = {}

    def _file_hash(self, path: Path) -> str:
        path = Path(path).resolve()
        if path not in self._files:
            self._files[path] = file_sha256(path)
        return self._files[path]

    def key(self, rig_path: Path, take_path: Path) -> str:
        """Rig file hash + take hash (+ its truth's) + ``code_hash``."""
        truth = truth_take_path(take_path)
        parts = [self._file_hash(rig_path), self._file_hash(take_path),
                 self._file_hash(truth) if truth.is_file() else "", self.code]
        return hashlib.sha256("/".join(parts).encode()).hexdigest()[:32]

    def get(self, key: str) -> dict | None:
        try:
            return json.loads((self.folder / f"{key}.json").read_text())["row"]
        except (OSError, ValueError, KeyError):
            return None

    def put(self, key: str, rig_label: str, take_label: str, row: dict) -> None:
        tmp = self.folder / f".{key}.{os.getpid()}.tmp"
        tmp.write_text(json.dumps({"rig": rig_label, "take": take_label, "row": row}))
        tmp.replace(self.folder / f"{key}.json")


def long_take_labels(takes: list[tuple[str, Path]]) -> set[str]:
    """The takes longer than ``LONG_TAKE_FRAMES`` (simulated and bulk takes are not counted)."""
    return {label for label, path in takes
            if not label.startswith(SIM_PREFIX) and not _is_bulk(label) and _frames(path) > LONG_TAKE_FRAMES}


def table_tasks(rigs: list[tuple[str, Path]], takes: list[tuple[str, Path]],
                long_takes: set[str] | None = None) -> list[tuple[str, Path, str, Path]]:
    """``(rig label, rig, take label, take)`` of every row the table has (``runs_on``), in table order."""
    long_takes = long_take_labels(takes) if long_takes is None else long_takes
    return [(rl, rp, tl, tp) for rl, rp in rigs for tl, tp in takes if runs_on(rl, tl, long_takes)]


def _frames(path: Path) -> int:
    try:
        return len(read_take(path).frames)
    except Exception:  # noqa: BLE001 - a take that does not read gets a row saying why (from its bake)
        return 0


def _is_bulk(take_label: str) -> bool:
    return any(take_label.startswith(prefix) for prefix in BULK_TAKES)


def _chunks(tasks: list, long_takes: set[str]) -> list[list]:
    """The tasks to bake in the order an interrupted run would want them, ``CHUNK`` takes of one rig at a time:
    every rig's ordinary takes (the real imports of YBot first), then the simulated takes, the long clips
    and last the bulk folders (hundreds of short clips on one rig)."""
    def tier(take_label: str) -> int:
        if take_label.startswith(SIM_PREFIX):
            return 1
        return 2 if take_label in long_takes else 3 if _is_bulk(take_label) else 0

    rigs = list(dict.fromkeys(t[0] for t in tasks))
    rank = {r: (not r.startswith("YBot"), i) for i, r in enumerate(rigs)}
    order = sorted(tasks, key=lambda t: (tier(t[2]), rank[t[0]]))  # stable: takes keep their order
    chunks: list[list] = []
    for task in order:
        last = chunks[-1] if chunks else None
        if last and last[0][0] == task[0] and tier(last[0][2]) == tier(task[2]) and len(last) < CHUNK:
            last.append(task)
        else:
            chunks.append([task])
    return chunks




def _row_line(row: dict) -> str:
    return (f"{row['rig']} × {row['take']}: IK off {_cell(row['ik_off'])} {_error(row['ik_off'])}"
            f" | IK on {_cell(row['ik_on'])} {_error(row['ik_on'])}")


def _lane(queue_: "queue.Queue", done: Callable[[tuple, dict, bool], None]) -> None:
    """One worker's loop: take a chunk, (re)start the persistent Blender on its rig, score its takes."""

    worker = None
    try:
        while True:
            try:
                chunk = queue_.get_nowait()
            except queue.Empty:
                return
            rig_path = str(chunk[0][1])
            if worker is None or worker.rig != rig_path:
                if worker is not None:
                    worker.stop()
                worker = BlenderWorker(rig_path, Limits(**ROW_LIMITS))
            for task in chunk:
                try:
                    reply = worker.ask({"kind": "root_row", "take": str(task[3])})
                except WorkerLost as e:  # a crash or a timeout: said in the row, not cached, next take restarts it
                    done(task, {"ik_off": {"skipped": str(e)}, "ik_on": {"skipped": str(e)}}, False)
                    continue
                if worker.worn_out():  # batch's own rule: a fresh Blender after so many takes or so much memory
                    worker.stop()
                if reply.get("ok"):
                    done(task, reply["row"], True)
                else:
                    error = reply.get("error") or "the worker could not score this take"
                    done(task, {"ik_off": {"skipped": error}, "ik_on": {"skipped": error}}, True)
    finally:
        if worker is not None:
            worker.stop()


def bounds_rows(rigs: list[tuple[str, Path]], takes: list[tuple[str, Path]], *, cache: RowCache | None = None,
                jobs: int = JOBS, cached_only: bool = False) -> list[dict]:
    """``score_row`` for every rig × take the table has (``runs_on``), printed as each finishes, in table order.

    Rows in ``cache`` are not baked again. The others run in ``jobs`` persistent Blender workers
    (``batch_worker``: one rig loaded once for its takes; the scene reset between takes), or in this
    process when ``jobs`` is 0. ``cached_only``: bake nothing; the rows not in ``cache`` say "not run"."""
    long_takes = long_take_labels(takes)
    tasks = table_tasks(rigs, takes, long_takes)
    rows: dict[tuple, dict] = {}
    keys = {task: cache.key(task[1], task[3]) for task in tasks} if cache is not None else {}
    todo = []
    for task in tasks:
        row = cache.get(keys[task]) if cache is not None else None
        if row is None:
            todo.append(task)
        else:
            rows[task] = {"rig": task[0], "take": task[2], **row}
    print(f"root_bounds: {len(tasks)} rows, {len(tasks) - len(todo)} cached, {len(todo)} to bake "
          f"({jobs or 'no'} workers)", flush=True)
    lock = threading.Lock()
    started = time.monotonic()

    def done(task: tuple, row: dict, keep: bool) -> None:
        with lock:
            rows[task] = {"rig": task[0], "take": task[2], **row}
            if cache is not None and keep:
                cache.put(keys[task], task[0], task[2], row)
            n = len(rows) - (len(tasks) - len(todo))
            rate = n / max(1e-9, time.monotonic() - started) * 60
            print(f"root_bounds [{n}/{len(todo)}, {rate:.1f} rows/min]: {_row_line(rows[task])}", flush=True)

    if cached_only:
        for task in todo:
            rows[task] = {"rig": task[0], "take": task[2], "ik_off": {"skipped": NOT_RUN}, "ik_on": {"skipped": NOT_RUN}}
    elif jobs <= 0:
        for task in todo:
            done(task, score_row(task[1], task[3]), True)
    elif todo:
        chunks: queue.Queue = queue.Queue()
        for chunk in _chunks(todo, long_takes):
            chunks.put(chunk)
        lanes = [threading.Thread(target=_lane, args=(chunks, done), daemon=True) for _ in range(min(jobs, len(todo)))]
        for lane in lanes:
            lane.start()
        for lane in lanes:
            lane.join()
    return [rows[task] for task in tasks if task in rows]


@register_section("root_bounds", "Hips height, steps and feet on real rigs and importer variants, every take, "
                                 "IK on and off")
def section_root_bounds(ctx: EvalContext) -> SectionResult:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return SectionResult("", skipped="needs the bpy module (run with a bpy venv: make eval)")
    try:  # the repository's test rigs: importable when eval runs in the repository root
        from_checkout("test_blend.variants")
    except ConfigError:
        return SectionResult("", skipped="test_blend/ (the fixture rigs) is not importable")
    rigs = eval_root.root_rigs(ctx, eval_root.work_dir(ctx, "root_rigs"))
    eval_root.UNREAD.clear()
    rows = bounds_rows(rigs, eval_root.root_takes(ctx), cache=RowCache(eval_root.work_dir(ctx, "root_rows")),
                       cached_only=ctx.cached_only)
    text = eval_root.root_table(rows)
    if eval_root.UNREAD:
        text += "\n\nNot takes (they do not read, so they have no row):\n" + "\n".join(
            f"* {label}: {why}" for label, why in sorted(eval_root.UNREAD.items()))
    return SectionResult(text, {"rows": rows, "not_takes": dict(eval_root.UNREAD)})


__all__ = ["ROW_CODE", "JOBS", "RowCache", "code_hash", "table_tasks", "bounds_rows"]
