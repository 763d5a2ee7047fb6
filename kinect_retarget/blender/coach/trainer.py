"""The coach's trainer: a bundled reference's source motion baked onto an armature through the ordinary bake."""

from __future__ import annotations

from pathlib import Path

import bpy

from ... import coach_report
from ...core.takeplan import trimmed
from ...errors import ConfigError, RigError
from ...io import read_take
from ..config import BakeOptions, SlotConfig
from ..takes.bake import bake_take

SAMPLES = Path(__file__).resolve().parents[3] / "samples"


def reference_source(name: str) -> tuple[Path, float | None, float | None]:
    """``(take file, start s, end s)`` a bundled reference was made from (tools/make_references.py)."""
    if name in coach_report.REFERENCE_SOURCES:
        start, end = coach_report.REFERENCE_SOURCES[name]
        return SAMPLES / "bvh" / coach_report.CMU_SOURCE, start, end
    if name.startswith("keraal_"):
        code = name.split("_", 1)[1].upper()
        return SAMPLES / "keraal" / f"G3-Kinect-{code}-P1T1-Unknown-C-0.txt", 0.3, None
    raise ConfigError(f"reference {name!r} has no bundled source motion; give the trainer an Action yourself")


def make_trainer(scene, trainer, reference: str, *, preset: str = "auto") -> bpy.types.Action:
    """Bake a bundled reference's source stretch onto ``trainer`` (an armature) and return the Action."""
    path, start, end = reference_source(reference)
    if not path.is_file():
        raise ConfigError(f"the trainer's source motion {path} is not installed; give the trainer an Action")
    take = read_take(path)
    t_last = take.frames[-1].t - take.frames[0].t
    take = trimmed(take, start or 0.0, 0.0 if end is None else max(t_last - end, 0.0))
    config = SlotConfig(trainer.name, preset=preset, use_smoothing=False, use_turning=False, lock_horizontal=True)
    actions = bake_take(scene, take, [config], BakeOptions())
    action = actions.get(trainer.name)
    if action is None:
        raise RigError(f"{trainer.name}: nothing was baked from {path.name}")
    action.name = f"trainer|{reference}"
    return action


__all__ = ["reference_source", "make_trainer"]
