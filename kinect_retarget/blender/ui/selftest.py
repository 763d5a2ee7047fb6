"""Check Installation: every part of the add-on run once from the installed package, on the bundled data.

``steps()`` is a generator: each ``next()`` does a bounded piece of one step
and yields a ``Work`` (what it just did: a capture tick, ``BAKE_CHUNK`` frames of
a bake, the BVH export of the recorded take, a moment of the retraining that
runs on a worker thread) or, when a step ends, its ``StepResult``. The
preferences' Check Installation button does one ``next()`` per timer event, so
Blender never blocks for a whole step; ``self_test()`` runs them all in a row.
Everything is made in a temporary folder and removed afterwards: objects,
Actions and meshes the steps add are deleted, the scene's frame range, current
frame, selection and active object are put back.
"""

from __future__ import annotations

import json
import platform
import shutil
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Callable, Iterator

import bpy

from ...io.krec import read_krec
from ..actions.model import DEFAULT_MODEL, load_model
from ..actions.teach import bundled_samples, train_model
from ..capture.extensions import live_session
from ..capture.reader import list_devices
from ..coach.trainer import make_trainer_steps, trainer_exercises
from ..config import BakeOptions, SlotConfig
from ..takes.bake import bake_take_steps

DATA = Path(__file__).resolve().parents[2] / "data"
SAMPLE_TAKE = DATA / "sample.krec"
MANNEQUIN_BLEND = DATA / "mannequin.blend"
MANNEQUIN = "Mannequin"
CAPTURE_TICKS = 30
REPLAY_SPEED = 1.0
BAKE_CHUNK = 8
"""Frames of frame-by-frame Blender work (depsgraph updates, constrained writes) per event of a bake."""
POLL_S = 1.0 / 30.0
"""How long ``self_test()`` waits between events that only wait (the reader's start, the retraining)."""
READER_START_S = 60.0
ID_COLLECTIONS = ("objects", "armatures", "meshes", "materials", "actions", "collections", "libraries")


CHECK = {"running": False, "done": 0, "results": [], "report": None}
"""The Check Installation button's job (``ui.operators``): progress and results the preferences draw."""


@dataclass
class StepResult:
    name: str
    passed: bool
    message: str
    seconds: float
    events: int = 1
    """How many pieces (timer events of the button) the step took."""
    max_frames: int = 0
    """The most frames of Blender work (bake, BVH export) one piece did."""


@dataclass
class Work:
    """What one event of a step did: ``frames`` of Blender work (0 for a wait, a tick or one call)."""

    step: str
    what: str
    frames: int = 0


def add_mannequin(scene) -> bpy.types.Object:
    """Append the bundled mannequin (armature and body) into ``scene``; returns the armature."""
    if not MANNEQUIN_BLEND.is_file():
        raise FileNotFoundError(f"the bundled character {MANNEQUIN_BLEND} is not installed; reinstall the extension")
    with bpy.data.libraries.load(str(MANNEQUIN_BLEND), link=False) as (src, dst):
        dst.objects = list(src.objects)
    arm = None
    for obj in dst.objects:
        if obj is None:
            continue
        scene.collection.objects.link(obj)
        if obj.type == "ARMATURE":
            arm = obj
    if arm is None:
        raise FileNotFoundError(f"{MANNEQUIN_BLEND} holds no armature; reinstall the extension")
    # An appended object's world matrix is only evaluated by the next depsgraph update: without it the
    # rig's rest data would read an identity matrix (its 90° X rotation and 0.01 scale left out).
    bpy.context.view_layer.update()
    return arm


class _Run:
    """State shared by the steps of one check, and the clean-up that removes what they made."""

    def __init__(self, scene):
        self.scene = scene
        self.tmp = Path(tempfile.mkdtemp(prefix="kinect_selftest_"))
        self.before = {c: set(getattr(bpy.data, c)[:]) for c in ID_COLLECTIONS}
        self.saved = (scene.frame_start, scene.frame_end, scene.frame_current, scene.render.fps,
                      scene.render.fps_base)
        view_layer = bpy.context.view_layer
        self.selected = [o for o in view_layer.objects if o.select_get()]
        self.active = view_layer.objects.active
        self.arm: bpy.types.Object | None = None
        self.take: Path | None = None

    def cleanup(self) -> None:
        for coll in ID_COLLECTIONS:
            data = getattr(bpy.data, coll)
            for block in [b for b in data[:] if b not in self.before[coll]]:
                try:
                    data.remove(block)
                except (ReferenceError, RuntimeError):
                    pass
        shutil.rmtree(self.tmp, ignore_errors=True)
        try:  # the scene and the selection as they were (unless a file load replaced them meanwhile)
            s = self.scene
            s.frame_start, s.frame_end, _, s.render.fps, s.render.fps_base = self.saved
            s.frame_set(self.saved[2])
            view_layer = bpy.context.view_layer
            for o in view_layer.objects:
                o.select_set(o in self.selected)
            view_layer.objects.active = self.active
        except ReferenceError:
            pass


def _step_reader_and_capture(run: _Run) -> Iterator[Work]:
    run.arm = add_mannequin(run.scene)
    session = live_session([SlotConfig(run.arm.name)], take_dir=run.tmp / "takes",
                           reader_args=["--source", "replay", "--input", str(SAMPLE_TAKE), "--loop",
                                        "--speed", f"{REPLAY_SPEED:g}"])
    rest = [tuple(pb.rotation_quaternion) for pb in run.arm.pose.bones]
    session.start(wait=False)  # the reader's start (a second or two) is waited for over events
    try:
        deadline = time.monotonic() + READER_START_S
        while not session.ready:
            session.tick()
            if time.monotonic() > deadline:
                raise RuntimeError(f"the reader did not say hello within {READER_START_S:.0f} s")
            yield Work("capture", "waiting for the reader")
        run.take = session.start_recording(run.tmp / "takes" / "selftest.krec")
        for _ in range(CAPTURE_TICKS):
            session.tick()
            yield Work("capture", "one capture tick")  # one tick per timer event of the button
        if session.reader_failed:
            raise RuntimeError(f"the reader stopped: {session.reader_error()}")
        moved = sum(tuple(pb.rotation_quaternion) != r for pb, r in zip(run.arm.pose.bones, rest))
    finally:
        run.take = session.stop() or run.take
    frames = len(read_krec(run.take).frames)
    if frames == 0:
        raise RuntimeError("the reader started but no frame reached the session")
    if moved == 0:
        raise RuntimeError(f"{frames} frames arrived but no bone of the mannequin moved")
    return (f"the reader replayed the sample take; {CAPTURE_TICKS} ticks moved {moved} bones of the mannequin "
            f"and recorded {frames} frames")


def _bake_steps(step: str, bake) -> Iterator[Work]:
    """A bake generator (``(frames done, frames)`` per step) as ``Work``; returns its value."""
    done, of = 0, None
    while True:
        try:
            now, total = next(bake)
        except StopIteration as end:
            return end.value
        frames = now - done if total == of and now >= done else now  # a new pass starts from 0
        done, of = now, total
        yield Work(step, "baking", frames)


def _step_bake_and_export(run: _Run) -> Iterator[Work]:
    if run.arm is None or run.take is None:
        raise RuntimeError("nothing was recorded (the capture step failed)")
    keyed = {}
    for mode in ("fk", "visual"):
        actions = yield from _bake_steps("bake", bake_take_steps(run.scene, run.take, [SlotConfig(run.arm.name)],
                                                                 BakeOptions(mode=mode), chunk=BAKE_CHUNK))
        action = actions.get(run.arm.name)
        if action is None:
            raise RuntimeError(f"the {mode} bake made no Action")
        keyed[mode] = action
    run.arm.animation_data.action = keyed["fk"]
    start, end = (int(round(v)) for v in keyed["fk"].frame_range)
    run.scene.frame_start, run.scene.frame_end = start, end  # put back by the clean-up
    view_layer = bpy.context.view_layer
    for o in view_layer.objects:
        o.select_set(False)
    run.arm.select_set(True)
    view_layer.objects.active = run.arm
    out = run.tmp / "selftest.bvh"
    result = bpy.ops.export_anim.bvh(filepath=str(out), frame_start=start, frame_end=end, root_transform_only=False)
    yield Work("bake", "BVH export of the recorded take", end - start + 1)
    if "FINISHED" not in result or not out.is_file() or "MOTION" not in out.read_text(errors="replace"):
        raise RuntimeError(f"the BVH export did not write a motion ({result})")
    return (f"baked the recorded take FK and visual ({end - start + 1} frames) "
            f"and exported {out.stat().st_size // 1024} KiB of BVH")


def _step_coach(run: _Run) -> Iterator[Work]:
    if run.arm is None:
        run.arm = add_mannequin(run.scene)
    names = trainer_exercises()
    if not names:
        raise RuntimeError("no trainer source motion is installed")
    for name in names:
        action = yield from _bake_steps("coach", make_trainer_steps(run.scene, run.arm, name, chunk=BAKE_CHUNK))
        bpy.data.actions.remove(action)
    return f"made a coach trainer for each of the {len(names)} bundled exercises ({', '.join(names)})"


def _retrain(tmp: Path):
    """Load the bundled model and retrain it on the bundled samples (no bpy: it runs on a worker thread)."""
    model = load_model(None)
    features, labels = bundled_samples(model.config)
    retrained = train_model(None, tmp / "retrained.npz", include_bundled=True, config=model.config)
    return model, features, labels, retrained


def _step_actions(run: _Run) -> Iterator[Work]:
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="kinect-selftest") as pool:
        job = pool.submit(_retrain, run.tmp)
        while not job.done():
            yield Work("actions", "retraining on a worker thread")
        model, features, labels, retrained = job.result()
    if len(retrained.classes) < 2:
        raise RuntimeError("retraining gave a model of fewer than two actions")
    return (f"loaded the bundled action model ({len(model.classes)} actions) and retrained it on the "
            f"{len(features)} bundled sample windows ({len(set(labels.tolist()))} actions)")


def _step_devices(run: _Run) -> str:
    found = list_devices()
    names = [d["name"] for d in found]
    return f"listed devices: {', '.join(names) if names else 'no sensor plugged in'}"


STEPS: tuple[tuple[str, str, Callable[[_Run], Iterator[Work] | str]], ...] = (
    ("capture", "Reader and live capture", _step_reader_and_capture),
    ("bake", "Bake and BVH export", _step_bake_and_export),
    ("coach", "Coach trainers", _step_coach),
    ("actions", "Action model and retraining", _step_actions),
    ("devices", "Device list", _step_devices),
)


def steps(scene=None) -> Iterator[StepResult | Work]:
    """Run the checks piece by piece: a ``Work`` for each bounded piece, a ``StepResult`` when a step
    ends (see the module docstring); cleans up when exhausted or closed."""
    run = _Run(scene or bpy.context.scene)
    try:
        for _key, label, fn in STEPS:
            t0 = time.perf_counter()
            events, max_frames = 1, 0
            try:
                out = fn(run)
                if not isinstance(out, str):
                    while True:
                        try:
                            work = next(out)
                        except StopIteration as done:
                            out = done.value
                            break
                        events, max_frames = events + 1, max(max_frames, work.frames)
                        yield work
                message, passed = out, True
            except Exception as e:  # a check reports any failure as its sentence; it never raises
                message, passed = f"{type(e).__name__}: {e}", False
            yield StepResult(label, passed, message, round(time.perf_counter() - t0, 3), events, max_frames)
    finally:
        run.cleanup()


def report(results: list[StepResult]) -> dict:
    """The whole check as a dict (the JSON written and the text copied for a bug report)."""
    package = sys.modules.get(__package__.rsplit(".", 2)[0])  # the add-on's root module, already imported
    return {"kinect_retarget": getattr(package, "__version__", "unknown"), "blender": bpy.app.version_string, "python": sys.version.split()[0],
            "platform": platform.platform(), "package": str(DATA.parent), "bake_chunk": BAKE_CHUNK,
            "passed": all(r.passed for r in results),
            "steps": [asdict(r) for r in results]}


def report_text(rep: dict) -> str:
    lines = [f"Kinect Retarget {rep['kinect_retarget']} on Blender {rep['blender']} (Python {rep['python']}, "
             f"{rep['platform']})", f"package: {rep['package']}"]
    for s in rep["steps"]:
        lines.append(f"[{'PASS' if s['passed'] else 'FAIL'}] {s['name']} ({s['seconds']:.1f} s, {s['events']} events): "
                     f"{s['message']}")
    lines.append("all steps passed" if rep["passed"] else "some steps failed")
    return "\n".join(lines)


def run_steps(scene=None) -> list[StepResult]:
    """Every step in a row, blocking (``self_test``, the button without a window): the results."""
    results = []
    for r in steps(scene):
        if isinstance(r, StepResult):
            results.append(r)
        elif r.frames == 0:
            time.sleep(POLL_S)  # a wait or a capture tick: the reader and the worker thread go on meanwhile
    return results


def self_test(report_path: str | Path | None = None) -> dict:
    """Run every check now (blocking) and return the report; also written as JSON to ``report_path``."""
    rep = report(run_steps())
    if report_path is not None:
        Path(report_path).write_text(json.dumps(rep, indent=2), encoding="utf-8")
    return rep


__all__ = ["CHECK", "SAMPLE_TAKE", "MANNEQUIN_BLEND", "BAKE_CHUNK", "StepResult", "Work", "STEPS", "add_mannequin",
           "steps", "run_steps", "report", "report_text", "self_test"]
