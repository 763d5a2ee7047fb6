"""The action recognizer's model for a slot: the bundled one or a user's ``.npz``; bindings checked against it."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from typing import Sequence

import bpy

from ...core.actions import ActionModel
from ...errors import ConfigError, KinectRetargetError, RigError
from ..config import ActionBinding

PACKAGE = Path(__file__).resolve().parents[2]  # kinect_retarget/
DEFAULT_MODEL = PACKAGE / "models" / "actions_default.npz"
BUNDLED_SAMPLES = PACKAGE / "data" / "action_samples.npz"
"""Window features of the bundled action samples (tools/make_bundled_data.py), added when retraining."""


def load_model(path: str | Path | None) -> ActionModel:
    """The slot's model: ``path`` (a ``.npz`` of ``classify train``), or the bundled one when empty."""
    path = Path(bpy.path.abspath(str(path))) if path else DEFAULT_MODEL
    if not path.is_file():
        raise ConfigError(f"action model {path} not found; pick a model file or leave it empty for the bundled one")
    return ActionModel.load(path)


@lru_cache(maxsize=1)
def bundled_labels() -> tuple[str, ...]:
    """The labels the bundled model knows (empty, with a console note, when it cannot be read)."""
    try:
        return tuple(str(c) for c in ActionModel.load(DEFAULT_MODEL).classes)
    except (KinectRetargetError, OSError) as e:  # a search field cannot report: say it once on the console
        print(f"Kinect Retarget: cannot read the bundled action model: {e}")
        return ()


def check_bindings(obj, model: ActionModel, bindings: Sequence[ActionBinding], idle: str = "") -> None:
    """``ConfigError``/``RigError`` naming the row when a label is not in the model or an Action is missing."""
    known = {str(c) for c in model.classes}
    for b in bindings:
        if b.label not in known:
            raise ConfigError(f"{obj.name}: action label {b.label!r} is not one the model knows "
                              f"({', '.join(sorted(known))}); pick one of those or retrain with it")
        if bpy.data.actions.get(b.action) is None:
            raise RigError(f"{obj.name}: Action {b.action!r} mapped to {b.label!r} is not in this file")
    if idle and bpy.data.actions.get(idle) is None:
        raise RigError(f"{obj.name}: idle Action {idle!r} is not in this file")


__all__ = ["DEFAULT_MODEL", "BUNDLED_SAMPLES", "load_model", "bundled_labels", "check_bindings"]
