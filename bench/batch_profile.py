"""Where a persistent batch worker's CPU seconds go, per 75-frame take: the floor under ``batch_take_cpu_s_75``.

Runs under bpy (``python -m bench.blender_bench batch_profile``): one
``batch_worker.Worker`` in this process bakes simulated takes exactly as a
batch does (IK on, dump and ``.blend`` written), and each stage's CPU seconds
(``time.process_time``: every thread of this process, Blender's depsgraph
threads included) and wall seconds are summed by wrapping the functions that do it. The first
take is not counted (first-time imports and caches). Stages, in the order a
take runs through them:

* ``read``: reading the take file; ``reload``: reopening the pristine rig;
  ``bind``: picking the armature, its rest data and preset;
* ``pipeline``: the numpy pipeline per performer (of which ``gate``: the
  plausibility gate, ``turning``: the turning filter);
* ``ik``: the IK pass (of which ``ik_setup``: adding the constraints and targets, ``ik_copies``: building
  the temporary rig copies, ``ik_eval``: the depsgraph updates that solve it);
* ``keys``: the keyer; ``dump``: evaluating every frame's bones and writing the
  ``.npz``; ``rest``: the rest of the take (mostly saving the ``.blend``).
"""

from __future__ import annotations

import inspect
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

from kinect_retarget import batch_worker
from kinect_retarget.batch import BakeOptions
from kinect_retarget.blender.rig import ik as IK
from kinect_retarget.blender.takes import headless
from kinect_retarget.core import plausibility, turning
from kinect_retarget.core.pipeline import PerformerPipeline
from .takes import BENCH_RIG, simulated_takes

STAGES = {  # stage: the (owner, attribute) whose calls it sums
    "read": [(batch_worker, "read_take")],
    "reload": [(headless, "load_rig_file")],
    "bind": [(headless, "pick_armature"), (headless, "rest_data"), (headless, "bound_rig")],
    "pipeline": [(PerformerPipeline, "run")],
    "gate": [(plausibility.PlausibilityGate, "update_take")],
    "turning": [(turning.TurningFilter, "update"), (turning.TurningFilter, "_relabel")],  # relabel and relabel_take call _relabel
    "ik": [(headless, "_apply_ik")],
    "ik_setup": [(IK.IKRig, "setup")],
    "ik_copies": [(IK._EvaluationCopies, "_build")],
    "ik_eval": [(IK, "_evaluate_in_batches")],
    "keys": [(headless, "bake_fk")],
    "dump": [(headless, "_write_dump")],
}
TOP = ("read", "reload", "bind", "pipeline", "ik", "keys", "dump")  # disjoint: their sum and ``rest`` make the take


class _Timers:
    """Wrap every stage's functions; ``cpu[stage]`` and ``wall[stage]`` sum their CPU and wall seconds.
    ``restore`` unwraps them."""

    def __init__(self):
        self.cpu = {s: 0.0 for s in STAGES}
        self.wall = {s: 0.0 for s in STAGES}
        self._saved = []
        for stage, targets in STAGES.items():
            for owner, name in targets:
                fn = getattr(owner, name)
                self._saved.append((owner, name, fn))
                setattr(owner, name, self._timed(stage, fn))

    def _timed(self, stage, fn):
        if inspect.isgeneratorfunction(fn):  # a step generator: its time is spent while it is iterated
            def timed_steps(*args, **kwargs):
                c, w = time.process_time(), time.perf_counter()
                try:
                    return (yield from fn(*args, **kwargs))
                finally:
                    self.cpu[stage] += time.process_time() - c
                    self.wall[stage] += time.perf_counter() - w

            return timed_steps

        def timed(*args, **kwargs):
            c, w = time.process_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu[stage] += time.process_time() - c
                self.wall[stage] += time.perf_counter() - w

        return timed

    def clear(self) -> None:
        self.cpu = dict.fromkeys(self.cpu, 0.0)
        self.wall = dict.fromkeys(self.wall, 0.0)

    def restore(self) -> None:
        for owner, name, fn in reversed(self._saved):
            setattr(owner, name, fn)


def batch_profile(n_takes: int, seconds: float = 2.5) -> dict:
    """``batch_profile_cpu_s_<stage>`` and ``batch_profile_wall_s_<stage>`` per take (and ``_total``, ``_wall``)
    over ``n_takes`` counted takes of ``seconds`` each."""
    with tempfile.TemporaryDirectory(prefix="kr-bench-profile-") as tmp:
        tmp = Path(tmp)
        takes = simulated_takes(tmp / "takes", n_takes + 1, seconds=seconds)
        options = asdict(BakeOptions(rig=str(BENCH_RIG)))
        worker = batch_worker.Worker(str(BENCH_RIG))
        timers = _Timers()
        try:
            total = wall = 0.0
            frames = []
            for i, take in enumerate(takes):
                out = tmp / "out" / take.stem
                out.mkdir(parents=True)
                request = {"id": i, "take": str(take), "out_dir": str(out), "name": take.stem, "options": options}
                if i == 0:
                    worker.bake(request, lambda message: None)
                    timers.clear()
                    continue
                c, w = time.process_time(), time.perf_counter()
                frames.append(worker.bake(request, lambda message: None)["frames"])
                total += time.process_time() - c
                wall += time.perf_counter() - w
        finally:
            timers.restore()
    n = len(frames)
    f = {f"batch_profile_cpu_s_{s}": v / n for s, v in timers.cpu.items()}
    f["batch_profile_cpu_s_total"] = total / n
    f["batch_profile_wall_s"] = wall / n
    f["batch_profile_cpu_s_rest"] = (total - sum(timers.cpu[s] for s in TOP)) / n
    f.update({f"batch_profile_wall_s_{s}": v / n for s, v in timers.wall.items()})
    f["batch_profile_wall_s_rest"] = (wall - sum(timers.wall[s] for s in TOP)) / n
    f["batch_profile_takes"] = n
    f["batch_profile_frames"] = int(round(sum(frames) / n))
    return f
