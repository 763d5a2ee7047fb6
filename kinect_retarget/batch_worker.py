"""A persistent headless Blender for ``batch``: start bpy once, load the rig once, then bake take after take.

``python -m kinect_retarget.batch_worker --rig RIG`` (a bpy Python) reads one
JSON request per line on stdin and answers with JSON lines on its own copy of
stdout; Blender's own messages (``Read blend: …``) go to stderr, so they can
never be taken for an answer. The parent side is ``batch.BlenderWorker``
(docs/USER_GUIDE.md, "Batch"). Requests and answers are plain JSON: nothing
received is executed or unpickled.

Each take runs exactly the ``bake`` command's code (``blender.takes.headless.bake``)
with the arguments ``bake`` would parse. Between takes the scene is reset by
reopening the rig's pristine ``.blend`` (a few ms): every Action, slot,
temporary object, constraint, pose and scene setting of take N is gone before
take N+1 starts. The rig is loaded once (a ``.fbx``/``.glb`` imported) and saved
as that pristine ``.blend``, uncompressed, in a private temporary folder; it is
reopened without its UI. The takes' ``.blend`` files are compressed when the rig
file was, as ``bake`` saves them (``--no-compress``: never).

A request with ``"kind": "root_row"`` and a ``take`` scores that take on the rig instead of baking it:
one row of the evaluation's root table (``cli.eval_root.score_row``: IK off and on, every frame checked),
answered in ``done`` as ``"row"`` (``make eval`` runs its rows in these workers, docs/EVALUATION.md §8).

Answers: ``{"event": "ready", "pid": …}`` once; per request ``{"event":
"started", "id": …, "frames": F}`` when the take is read (the parent scales the
take's time limit with F), then ``{"event": "done", "id": …, "ok": true|false,
"frames": F, "rss_mb": …, "error": "one line"}``.

Testing hook: ``KINECT_RETARGET_BATCH_FAULTS="crash:NAME,hang:NAME"`` makes
this worker die by SIGSEGV, or stop answering, when it bakes the take whose
output name is NAME (how ``tests/core/test_batch.py`` shows a crashing and a
hanging take each fail alone).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import time
import traceback
from functools import lru_cache
from pathlib import Path

from .batch import BakeOptions
from .cli import build_parser
from .errors import ConfigError, FormatError, KinectRetargetError
from .io import read_take


def _protocol_stream():
    """A private copy of stdout for answers; fd 1 (C-level prints included) goes to stderr from now on."""
    fd = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return os.fdopen(fd, "w", buffering=1)


def rss_mb() -> float:
    """This process's resident memory now (Linux ``/proc``), else its peak (``getrusage``)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        import resource  # POSIX only; Linux never gets here

        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        return peak / 2**20 if sys.platform == "darwin" else peak / 1024


@lru_cache(maxsize=1)
def _parser():
    """The ``bake`` command's parser, built once per worker (building it costs more than parsing a take's
    arguments)."""
    return build_parser("bake")


def bake_kwargs(request: dict) -> dict:
    """The ``headless.bake`` keyword arguments the ``bake`` command would pass for this request."""
    opts = BakeOptions(**request["options"])
    argv = opts.bake_args(Path(request["take"]), Path(request["out_dir"]), request["name"])
    args = _parser().parse_args(argv)
    return dict(out=args.out, armature=args.armature, preset=args.preset, use_filter=not args.no_filter,
                use_root=not args.no_root, use_ik=not args.no_ik, smoothing=args.smoothing, body=args.body,
                bvh=args.bvh, fbx=args.fbx, dump=args.dump, compress=False if args.no_compress else None)


def _fault(name: str) -> str | None:
    for item in os.environ.get("KINECT_RETARGET_BATCH_FAULTS", "").split(","):
        kind, _, target = item.partition(":")
        if target and target == name:
            return kind
    return None


def error_line(exc: BaseException) -> str:
    """The one line the ``bake`` command would end with for this exception (``cli.main``'s wording)."""
    if isinstance(exc, (ConfigError, FormatError, FileNotFoundError, IsADirectoryError, PermissionError,
                        KinectRetargetError)):
        return f"error: {exc}"
    lines = traceback.format_exception_only(type(exc), exc)
    return lines[-1].strip() if lines else type(exc).__name__


class Worker:
    """One loaded rig; ``bake`` runs one request (under bpy)."""

    def __init__(self, rig: str):
        from .blender.takes import headless  # bpy: only after main() has moved Blender's own prints off the answer stream

        import bpy  # likewise

        self.headless = headless
        self.rig = str(rig)
        self.blender_tmp = bpy.app.tempdir  # Blender's session folder, which it removes when it exits
        self.compressed = headless.rig_file_compressed(self.rig)  # how `bake` would save the takes
        headless.load_rig_file(self.rig)
        self._private = tempfile.TemporaryDirectory(prefix="kr-worker-")
        os.chmod(self._private.name, 0o700)
        self.pristine = str(Path(self._private.name) / "rig.blend")
        # Uncompressed: reopening it skips the rig file's decompression (the takes are saved as `bake` would).
        # Not reopened here: every request opens it first.
        bpy.ops.wm.save_as_mainfile(filepath=self.pristine, check_existing=False, copy=True, compress=False)

    def close(self) -> None:
        """Remove this worker's files: its pristine rig and Blender's session temporary folder (what Blender's
        own exit would remove; ``main`` ends the process without that exit)."""
        self._private.cleanup()
        shutil.rmtree(self.blender_tmp, ignore_errors=True)

    def bake(self, request: dict, answer) -> dict:
        kwargs = bake_kwargs(request)
        if kwargs["compress"] is None:
            kwargs["compress"] = self.compressed
        take = read_take(request["take"])
        answer({"event": "started", "id": request["id"], "frames": len(take.frames)})
        fault = _fault(request["name"])
        if fault == "crash":
            os.kill(os.getpid(), signal.SIGSEGV)
        elif fault == "hang":
            while True:
                time.sleep(60)
        summary = self.headless.bake(request["take"], self.pristine, take=take, report=lambda line: None,
                                     load_ui=False, **kwargs)
        return {"frames": summary.frames}

    def root_row(self, request: dict, answer) -> dict:
        """One row of the root table for ``request["take"]`` on this rig (``cli.eval_root.score_row``)."""
        # Imported here: only ``make eval``'s workers score rows, and the evaluation's modules are a tenth
        # of a second of every batch worker's start-up.
        from .cli.eval_root import score_row

        take = read_take(request["take"])
        answer({"event": "started", "id": request["id"], "frames": len(take.frames)})
        return {"frames": len(take.frames), "row": score_row(self.pristine, request["take"], take=take)}


def main(argv: list[str] | None = None) -> int:
    out = _protocol_stream()
    parser = argparse.ArgumentParser(prog="kinect_retarget.batch_worker")
    parser.add_argument("--rig", required=True)
    args = parser.parse_args(argv)

    def answer(message: dict) -> None:
        out.write(json.dumps(message) + "\n")
        out.flush()

    started = time.perf_counter()
    try:
        worker = Worker(args.rig)
    except Exception as e:  # the parent fails the take with this line and does not retry forever
        answer({"event": "failed", "error": error_line(e)})
        return 2
    answer({"event": "ready", "pid": os.getpid(), "seconds": round(time.perf_counter() - started, 3),
            "rss_mb": round(rss_mb(), 1)})
    for line in sys.stdin:
        if not line.strip():
            continue
        try:
            request = json.loads(line)
            rid = request["id"]
        except (ValueError, KeyError, TypeError):
            answer({"event": "done", "id": None, "ok": False, "error": "unreadable request"})
            continue
        t0 = time.perf_counter()
        try:
            run = worker.root_row if request.get("kind") == "root_row" else worker.bake
            result = run(request, answer)
            reply = {"ok": True, **result}
        except Exception as e:  # one take's error is that take's result; the worker bakes on
            reply = {"ok": False, "error": error_line(e)}
        answer({"event": "done", "id": rid, **reply, "seconds": round(time.perf_counter() - t0, 3),
                "rss_mb": round(rss_mb(), 1)})
    worker.close()
    out.close()
    return 0


if __name__ == "__main__":
    code = main()
    if code != 0:
        sys.exit(code)
    # A worker that baked ends without Blender's teardown (freeing every data-block and module: ~0.07 s, which
    # the batch waits for): its answers are flushed and ``Worker.close`` removed its files.
    sys.stderr.flush()
    os._exit(0)
