"""What a capture runs besides posing: action-driven slots, coach mode and teaching a labelled take.

Each is a ``SessionExtension``: ``CaptureSession`` calls its hooks and knows
nothing else about it (docs/DESIGN.md#capture):

* ``on_start(session)`` once the reader has said hello and the rigs are bound
  (an error aborts the start; extensions already started get ``on_stop``);
* ``on_frame(session, frame, live, by_id)`` for every received frame, with
  the slot → body id binding and the frame's bodies by id;
* ``on_pose(session)`` each tick that poses, after the pipeline ran and before
  the poses are written;
* ``on_tick(session)`` at the end of every tick, posed or not;
* ``on_stop(session)`` when the capture ends, before the take is closed.

``claimed_slots()`` are slots the session must not pose joint by joint;
``joint_colours(session, slot)`` colours the overlay's skeleton.
``live_session`` builds a session with the add-on's own extensions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import bpy

from ...core.actions import ActionRecognizer
from ...errors import ConfigError
from ...io.krec import new_take_path
from ..actions.model import load_model
from ..actions.player import ActionRigPlayer
from ..actions.teach import TEACH_MANIFEST, check_label, teach_entry
from ..coach.live import CoachLive
from ..config import CoachConfig
from ..rig import anim
from .session import CaptureSession

TEACH_FOLDER = "teach"


class SessionExtension:
    """Hooks a capture session calls; every one does nothing unless overridden."""

    def on_start(self, session) -> None:
        pass

    def on_frame(self, session, frame, live: dict, by_id: dict) -> None:
        pass

    def on_pose(self, session) -> None:
        pass

    def on_tick(self, session) -> None:
        pass

    def on_stop(self, session) -> None:
        pass

    def claimed_slots(self) -> tuple:
        return ()

    def joint_colours(self, session, slot: int):
        return None


def _scene_fps() -> float:
    return anim.scene_fps(bpy.context.scene)


class ActionSlots(SessionExtension):
    """Every slot in mode "actions": its ``ActionRigPlayer`` hears the slot's world body and plays the Actions."""

    def __init__(self):
        self.players: dict[int, ActionRigPlayer] = {}

    def on_start(self, session) -> None:
        fps = _scene_fps()
        players = {}
        try:
            for perf in session.performers:
                config = perf.config
                if getattr(config, "mode", "pose") != "actions":
                    continue
                players[perf.index] = ActionRigPlayer(perf.obj, load_model(config.action_model), config.actions,
                                                      idle_action=config.idle_action, fps=fps)
        except BaseException:
            for player in players.values():
                player.close()
            raise
        self.players = players

    def on_frame(self, session, frame, live: dict, by_id: dict) -> None:
        for slot, body_id in live.items():
            player = self.players.get(slot)
            if player is not None:
                player.feed(frame.t, *session.world_body(by_id[body_id]))

    def on_pose(self, session) -> None:
        for player in self.players.values():
            player.update()

    def on_stop(self, session) -> None:
        """Close the players (their NLA tracks go; the rigs' own Actions come back)."""
        for player in self.players.values():
            player.close()
        self.players = {}

    def claimed_slots(self) -> tuple:
        return tuple(self.players)

    def reload_model(self, slot: int, model_path: str) -> None:
        """Swap the recognizer of a running action slot for the model at ``model_path``."""
        player = self.players.get(slot)
        if player is None:
            return
        player.model = load_model(model_path)
        player.recognizer = ActionRecognizer(player.model)


class Coaching(SessionExtension):
    """Coach mode on one slot: ``CoachLive`` hears the slot's world body, colours its skeleton."""

    def __init__(self, config: CoachConfig):
        self.config = config
        self.coach: CoachLive | None = None

    def on_start(self, session) -> None:
        self.coach = CoachLive(self.config, fps=_scene_fps())

    def on_frame(self, session, frame, live: dict, by_id: dict) -> None:
        body_id = live.get(self.config.slot)
        if self.coach is not None and body_id is not None:
            self.coach.feed(frame.t, *session.world_body(by_id[body_id]))

    def on_pose(self, session) -> None:
        if self.coach is not None:
            self.coach.update()

    def on_stop(self, session) -> None:
        if self.coach is not None:
            self.coach.close()
            self.coach = None

    def joint_colours(self, session, slot: int):
        return self.coach.colours() if self.coach is not None and slot == self.config.slot else None


@dataclass
class TeachRecording:
    """A labelled take being recorded for ``seconds`` (session clock); its manifest is in ``folder``."""

    label: str
    folder: Path
    take: Path
    ends_at: float


class Teaching(SessionExtension):
    """Records a labelled take for a set time and lists it in the teach manifest."""

    def __init__(self):
        self.recording: TeachRecording | None = None

    def on_tick(self, session) -> None:
        if self.recording is not None and session.clock() >= self.recording.ends_at:
            self.finish(session)

    def on_stop(self, session) -> None:
        if self.recording is not None:
            self.finish(session)

    def start(self, session, label: str, seconds: float) -> Path:
        """Record the performers for ``seconds`` under ``label``; returns the take being written."""
        if session.header is None:
            raise ConfigError("start the capture before teaching an action")
        if session.recording or self.recording is not None:
            raise ConfigError("a take is already recording; stop it before teaching an action")
        if seconds < 2.0:
            raise ConfigError(f"record at least 2 s of an action (windows are 1.5 s long); got {seconds:g} s")
        check_label(label)  # before recording, so nothing records for nothing
        folder = teach_folder(session.take_dir)
        take = session.start_recording(new_take_path(folder, stem=label))
        self.recording = TeachRecording(label, folder, take, session.clock() + seconds)
        return take

    def finish(self, session) -> Path | None:
        """Close the labelled take and add it to the teach manifest; returns the take."""
        teach, self.recording = self.recording, None
        if teach is None:
            return None
        take = session.stop_recording()
        if take is None:
            return None
        teach_entry(teach.folder / TEACH_MANIFEST, take, teach.label)
        session.add_event(f"taught {teach.label!r}: {take.name} added to {teach.folder / TEACH_MANIFEST}")
        return take


def live_extensions(coach: CoachConfig | None = None) -> list[SessionExtension]:
    """The add-on's extensions: action slots, teaching, and coach mode when ``coach`` is given."""
    return [Teaching(), ActionSlots()] + ([Coaching(coach)] if coach is not None else [])


def live_session(slots, *, coach: CoachConfig | None = None, **kwargs) -> CaptureSession:
    """A (not yet started) ``CaptureSession`` with ``live_extensions(coach)``; ``kwargs`` go to the session."""
    return CaptureSession(slots, extensions=live_extensions(coach), **kwargs)


def _find(session, kind: type):
    if session is None:
        return None
    return next((e for e in session.extensions if isinstance(e, kind)), None)


def action_players(session) -> dict:
    """slot → ``ActionRigPlayer`` of the running action slots (empty when there are none)."""
    ext = _find(session, ActionSlots)
    return {} if ext is None else ext.players


def coach_of(session) -> CoachLive | None:
    """The running coach, or None when coach mode is off."""
    ext = _find(session, Coaching)
    return None if ext is None else ext.coach


def coach_config_of(session) -> CoachConfig | None:
    ext = _find(session, Coaching)
    return None if ext is None else ext.config


def teaching(session) -> TeachRecording | None:
    """The labelled take being recorded, or None."""
    ext = _find(session, Teaching)
    return None if ext is None else ext.recording


def teach_folder(take_dir: str | Path | None) -> Path:
    if not take_dir:
        raise ConfigError("no take folder set; choose one in the add-on preferences before teaching an action")
    return Path(take_dir) / TEACH_FOLDER


def start_teaching(session, label: str, seconds: float) -> Path:
    """Record the performers for ``seconds`` under ``label`` (the session's ``Teaching``); returns the take."""
    ext = _find(session, Teaching)
    if ext is None:
        raise ConfigError("this capture cannot teach actions; start it from the Kinect sidebar")
    return ext.start(session, label, seconds)


def finish_teaching(session) -> Path | None:
    ext = _find(session, Teaching)
    return None if ext is None else ext.finish(session)


def reload_model(session, slot: int, model_path: str) -> None:
    """Swap the recognizer of a running action slot for the model at ``model_path``."""
    ext = _find(session, ActionSlots)
    if ext is not None:
        ext.reload_model(slot, model_path)


__all__ = ["SessionExtension", "ActionSlots", "Coaching", "Teaching", "TeachRecording", "live_extensions",
           "live_session", "action_players", "coach_of", "coach_config_of", "teaching", "teach_folder",
           "start_teaching", "finish_teaching", "reload_model", "TEACH_FOLDER"]
