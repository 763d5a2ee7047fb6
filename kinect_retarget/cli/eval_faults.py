"""The fault-injected simulator takes of the ``root_bounds`` table, and ``eval all --sections root_faults``.

Every fault mode of the simulator (docs/SIMULATOR.md "Fault injection") on the 131_03 hop, the
two real failures reproduced on CMU 13_29 (a squat whose legs are mis-tracked from the first
frame; two people, the performer's legs hidden by the other), and the two clips clean. ``fault_takes``
writes each take with its truth beside it (the true joints as a take, every joint tracked, present
where the performer is: ``eval_root.truth_take_path``) and is one of ``eval_root.TAKE_SOURCES``, so
these takes are rows of the one ``root_bounds`` table (on the Mixamo fixture and YBot by FBX import,
``eval_root.SIM_RIGS``), scored by the same ``core.rootbounds`` checker as every real take, plus the
Hips error against the truth baked the same way (same rig, same IK setting, its σ from the true
joints). The ``root_faults`` section prints those rows alone (a quicker re-run of part of the table).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.skeleton import TRACKED, Body, Frame, Take, TakeHeader
from ..errors import ConfigError
from ..io.bvh import simulate_bvh
from ..io.krec import write_krec
from . import eval_root, from_checkout
from .eval import EvalContext, SectionResult, register_section
from .eval_rows import RowCache, bounds_rows

HOP = "bvh/scaled_131_03.bvh"
SQUATS = "bvh/CMU_13_29.bvh"
TAKES = (
    ("hop clean", HOP, ()),
    ("hop legs_mistracked", HOP, ("legs_mistracked",)),
    ("hop legs_occluded", HOP, ("legs_occluded",)),
    ("hop cropped_knees", HOP, ("cropped_knees",)),
    ("hop enter_leave", HOP, ("enter_leave",)),
    ("hop id_swap", HOP, ("id_swap",)),
    ("hop joint_jump", HOP, ("joint_jump",)),
    ("squats clean", SQUATS, ()),
    ("squats legs_mistracked (failure 2)", SQUATS, ("legs_mistracked",)),
    ("squats legs_occluded (failure 3)", SQUATS, ("legs_occluded",)),
)
SEED = 1


def truth_take(take, truth: dict):
    """The true joints as a take (Blender world, every joint tracked), present where ``take``'s body "1" is."""
    joints = np.asarray(truth["joints"], dtype=np.float64)
    frames = []
    for i, f in enumerate(take.frames):
        here = any(b.id == "1" for b in f.bodies)
        body = Body(id="1", positions=joints[i].copy(), states=np.full(len(joints[i]), TRACKED, np.int8))
        bodies = [body] if here else []
        frames.append(Frame(t=f.t, seq=i, bodies=bodies))
    h = take.header
    return Take(TakeHeader(joint_set=h.joint_set, fps=h.fps, source=f"truth:{h.source}", space="blender_world",
                           swaps_when_back_facing=False), frames)


def write_fault_take(label: str, clip: Path, faults: tuple[str, ...], folder: Path) -> Path:
    """Simulate ``clip`` with ``faults`` (seed ``SEED``, camera in front at 3 m) into ``folder``: the take and
    its truth take (``eval_root.truth_take_path``). Returns the take's path."""
    take, truth = simulate_bvh(clip, seed=SEED, faults=faults)
    path = folder / (label.split(" (")[0].replace(" ", "_") + ".krec")
    write_krec(path, take)
    write_krec(eval_root.truth_take_path(path), truth_take(take, truth))
    return path


def fault_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """Every take of ``TAKES`` whose clip is in ``samples/``, written into the eval's ``root_faults`` folder."""
    folder = eval_root.work_dir(ctx, "root_faults")
    out = []
    for label, clip, faults in TAKES:
        if (ctx.samples / clip).is_file():
            out.append((eval_root.SIM_PREFIX + label, write_fault_take(label, ctx.samples / clip, faults, folder)))
    return out


eval_root.TAKE_SOURCES.append(fault_takes)


@register_section("root_faults", "the simulator rows of root_bounds alone: Hips error against the truth and "
                                 "the bounds on fault-injected takes")
def section_root_faults(ctx: EvalContext) -> SectionResult:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return SectionResult("", skipped="needs Blender's bpy module (run with .venv/bpy45/bin/python)")
    if not (ctx.samples / HOP).is_file():
        return SectionResult("", skipped=f"no {ctx.samples / HOP}")
    try:
        from_checkout("test_blend.variants")
    except ConfigError:
        return SectionResult("", skipped="test_blend/ (the fixture rigs) is not importable")
    rigs = eval_root.root_rigs(ctx, eval_root.work_dir(ctx, "root_rigs"), only=eval_root.SIM_RIGS)
    cache = RowCache(eval_root.work_dir(ctx, "root_rows"))
    rows = bounds_rows(rigs, fault_takes(ctx), cache=cache, cached_only=ctx.cached_only)
    return SectionResult(eval_root.root_table(rows), {"rows": rows})


__all__ = ["TAKES", "truth_take", "write_fault_take", "fault_takes"]
