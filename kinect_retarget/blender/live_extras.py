"""What a capture session runs besides posing: action-driven slots, coach mode and teaching a labelled take.

``CaptureSession`` calls ``start`` once the reader has said hello, ``stop``
when it ends and ``teach_tick`` every tick while a labelled take records; the
action players and the coach themselves live in ``actions_live`` and
``coach_live``. Keeping this glue here leaves the session's own code about
the reader, the slots and the poses.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import bpy

from ..errors import ConfigError
from .actions_live import TEACH_MANIFEST, ActionRigPlayer, check_label, load_model, teach_entry
from .coach_live import CoachConfig, CoachLive

TEACH_FOLDER = "teach"


def coach_config_from_settings(settings) -> CoachConfig | None:
    """The sidebar's coach settings (``props.KinectSettings``), or None when coach mode is off."""
    if not settings.use_coach:
        return None
    if settings.coach_slot >= len(settings.slots):
        raise ConfigError(f"coach mode follows performer {settings.coach_slot + 1}, but there are only "
                          f"{len(settings.slots)}; pick another performer")
    trainer = settings.coach_trainer.name if settings.coach_trainer is not None else ""
    return CoachConfig(slot=settings.coach_slot, reference=settings.coach_reference or "squat",
                       seated=settings.coach_seated, trainer=trainer)


def _scene_fps() -> float:
    from .takebake import scene_fps

    return scene_fps(bpy.context.scene)


def start(session) -> None:
    """Make the action players of every "actions" slot and the coach (errors abort the start, by name)."""
    fps = _scene_fps()
    players = {}
    try:
        for perf in session.performers:
            config = perf.config
            if getattr(config, "mode", "pose") != "actions":
                continue
            players[perf.index] = ActionRigPlayer(perf.obj, load_model(config.action_model), config.actions,
                                                  idle_action=config.idle_action, fps=fps)
        session.action_players = players
        if session.coach_config is not None:
            session.coach = CoachLive(session.coach_config, fps=fps)
    except BaseException:
        for player in players.values():
            player.close()
        session.action_players = {}
        raise


def stop(session) -> None:
    """Close the players and the coach (their NLA tracks go; the rigs' own Actions come back)."""
    if session.teach is not None:
        finish_teaching(session)
    for player in session.action_players.values():
        player.close()
    session.action_players = {}
    if session.coach is not None:
        session.coach.close()
        session.coach = None


def reload_model(session, slot: int, model_path: str) -> None:
    """Swap the recognizer of a running action slot for the model at ``model_path``."""
    player = session.action_players.get(slot)
    if player is None:
        return
    from ..core.actions import ActionRecognizer

    player.model = load_model(model_path)
    player.recognizer = ActionRecognizer(player.model)


# ---------------------------------------------------------------- teaching


@dataclass
class TeachRecording:
    """A labelled take being recorded for ``seconds`` (session clock); its manifest is in ``folder``."""

    label: str
    folder: Path
    take: Path
    ends_at: float


def teach_folder(take_dir: str | Path | None) -> Path:
    if not take_dir:
        raise ConfigError("no take folder set; choose one in the add-on preferences before teaching an action")
    return Path(take_dir) / TEACH_FOLDER


def start_teaching(session, label: str, seconds: float) -> Path:
    """Record the performers for ``seconds`` under ``label``; returns the take being written."""
    if session.header is None:
        raise ConfigError("start the capture before teaching an action")
    if session.recording or session.teach is not None:
        raise ConfigError("a take is already recording; stop it before teaching an action")
    if seconds < 2.0:
        raise ConfigError(f"record at least 2 s of an action (windows are 1.5 s long); got {seconds:g} s")
    check_label(label)  # before recording, so nothing records for nothing
    folder = teach_folder(session.take_dir)
    from .session import new_take_path

    take = session.start_recording(new_take_path(folder, stem=label))
    session.teach = TeachRecording(label, folder, take, session.clock() + seconds)
    return take


def teach_tick(session) -> None:
    if session.teach is not None and session.clock() >= session.teach.ends_at:
        finish_teaching(session)


def finish_teaching(session) -> Path | None:
    """Close the labelled take and add it to the teach manifest; returns the take."""
    teach, session.teach = session.teach, None
    if teach is None:
        return None
    take = session.stop_recording()
    if take is None:
        return None
    teach_entry(teach.folder / TEACH_MANIFEST, take, teach.label)
    session._events.append(f"taught {teach.label!r}: {take.name} added to {teach.folder / TEACH_MANIFEST}")
    return take


__all__ = ["coach_config_from_settings", "start", "stop", "reload_model", "TeachRecording", "teach_folder",
           "start_teaching", "teach_tick", "finish_teaching", "TEACH_FOLDER"]
