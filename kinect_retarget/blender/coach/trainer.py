"""The coach's trainer: a bundled reference's source motion baked onto an armature through the ordinary bake."""

from __future__ import annotations

from pathlib import Path

import bpy

from ... import coach_report
from ...core.steps import drain
from ...core.takeplan import trimmed
from ...errors import ConfigError, RigError
from ...io import read_take
from ..config import BakeOptions, SlotConfig
from ..rig.ik import BATCH_FRAMES
from ..takes.bake import bake_take_steps

TRAINERS = Path(__file__).resolve().parents[2] / "data" / "trainers"
"""Each bundled reference's source stretch, trimmed, as a take (written by tools/make_bundled_data.py)."""


def reference_source(name: str) -> tuple[Path, float | None, float | None]:
    """``(take file, start s, end s)`` of a bundled reference's source motion, shipped inside the package."""
    if name in coach_report.REFERENCE_SOURCES or name.startswith("keraal_"):
        return TRAINERS / f"{name}.krec", None, None
    raise ConfigError(f"reference {name!r} has no bundled source motion; give the trainer an Action yourself")


def trainer_exercises() -> list[str]:
    """The bundled exercises a trainer can be made for."""
    return sorted(p.stem for p in TRAINERS.glob("*.krec"))


def make_trainer(scene, trainer, reference: str, *, preset: str = "auto") -> bpy.types.Action:
    """Bake a bundled reference's source stretch onto ``trainer`` (an armature) and return the Action."""
    return drain(make_trainer_steps(scene, trainer, reference, preset=preset))


def make_trainer_steps(scene, trainer, reference: str, *, preset: str = "auto", chunk: int = BATCH_FRAMES):
    """``make_trainer`` as a generator over the bake's steps (``takes.bake.bake_take_steps``)."""
    path, start, end = reference_source(reference)
    if not path.is_file():
        raise ConfigError(f"the trainer's source motion {path} is not installed; give the trainer an Action")
    take = read_take(path)
    t_last = take.frames[-1].t - take.frames[0].t
    take = trimmed(take, start or 0.0, 0.0 if end is None else max(t_last - end, 0.0))
    config = SlotConfig(trainer.name, preset=preset, use_smoothing=False, use_turning=False, lock_horizontal=True)
    actions = yield from bake_take_steps(scene, take, [config], BakeOptions(), chunk=chunk)
    action = actions.get(trainer.name)
    if action is None:
        raise RigError(f"{trainer.name}: nothing was baked from {path.name}")
    action.name = f"trainer|{reference}"
    return action


__all__ = ["TRAINERS", "reference_source", "trainer_exercises", "make_trainer", "make_trainer_steps"]
