"""Coach mode live (docs/DESIGN.md#coach-mode): a trainer character demonstrates, the performer follows and is scored.

``CoachLive`` wraps ``core.coach.OnlineCoach`` for one performer slot: the
session feeds it the slot's world body every received frame, and the
sidebar reads the repetition count, the last repetition's score, each body
part's deviation and the hint. The trainer is any armature with an Action
(``coach.trainer.make_trainer`` bakes a bundled reference's source stretch onto it through
the ordinary bake pipeline); live it loops that Action on an NLA strip whose
time the coach sets each tick, so the scene's frame is never touched. The
overlay colours the performer's skeleton by each part's deviation
(``bone_colours``). ``save_report`` writes the session's CSV and HTML via
``coach_report.save_session``; ``delete_session`` removes one.
"""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ... import coach_report
from ...core import coach
from ...core.skeleton import NUM_JOINTS, J
from ...errors import ConfigError, RigError
from ..actions.player import action_local_frame
from ..config import CoachConfig
from ..rig import anim

TRAINER_TRACK = "Kinect trainer"


def bone_colours(part_deviation: dict[str, float], tolerance_deg: float) -> np.ndarray:
    """Colour ``(25, 4)`` per canonical joint (the bone ending there): green at 0°, red at ``2·tolerance``."""
    joint_part = _joint_parts()
    colours = np.tile(np.array([0.6, 0.6, 0.6, 1.0], dtype=np.float32), (NUM_JOINTS, 1))
    for j, part in joint_part.items():
        if part not in part_deviation:
            continue
        x = float(np.clip(part_deviation[part] / max(2.0 * tolerance_deg, 1e-6), 0.0, 1.0))
        colours[j] = (x, 1.0 - x, 0.15, 1.0)
    return colours


def _joint_parts() -> dict[int, str]:
    """Canonical joint index → the body part whose angle the bone ending there shows."""
    parts = {"trunk": ("SpineMid", "SpineShoulder", "Neck", "Head")}
    for side, s in (("left", "Left"), ("right", "Right")):
        parts[f"{side} shoulder"] = (f"Shoulder{s}", f"Elbow{s}")
        parts[f"{side} elbow"] = (f"Wrist{s}", f"Hand{s}", f"HandTip{s}", f"Thumb{s}")
        parts[f"{side} hip"] = (f"Hip{s}", f"Knee{s}")
        parts[f"{side} knee"] = (f"Ankle{s}", f"Foot{s}")
    return {J[n]: part for part, names in parts.items() for n in names}


class CoachLive:
    """One coached performer: feed world bodies, read ``repetitions``, ``last``, ``part_deviation``, ``hint``."""

    def __init__(self, config: CoachConfig, *, fps: float = 30.0):
        self.config = config
        self.reference = coach_report.load_reference(config.reference, seated=config.seated)
        self.coach = coach.OnlineCoach(self.reference)
        self.fps = fps
        self.now: float | None = None
        self._t0: float | None = None
        self._trainer_strip = None
        self.trainer_name = config.trainer
        if config.trainer:
            self._start_trainer()

    # ------------------------------------------------------------ trainer

    def _start_trainer(self) -> None:
        obj = bpy.data.objects.get(self.trainer_name)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"coach trainer {self.trainer_name!r} is not an armature in this file; pick it again")
        action, _slot = anim.active(obj)
        if action is None:
            track = obj.animation_data.nla_tracks.get(TRAINER_TRACK) if obj.animation_data else None
            if track is not None and track.strips:
                action = track.strips[0].action
        if action is None:
            raise RigError(f"coach trainer {obj.name!r} has no Action to demonstrate; press 'Make Trainer' "
                           "or give it one")
        self._saved = (action, _slot, obj.animation_data.use_nla)
        ad = obj.animation_data
        old = ad.nla_tracks.get(TRAINER_TRACK)
        if old is not None:
            ad.nla_tracks.remove(old)
        ad.action = None
        ad.use_nla = True
        strip = anim.push_to_nla(obj, action, anim.slot_for(action, obj), track=TRAINER_TRACK,
                                 start=float(action.frame_range[0]))
        strip.extrapolation = "HOLD"
        strip.use_animated_time = True
        for fc in strip.fcurves:
            fc.mute = True
        self._trainer_strip = strip

    def _update_trainer(self) -> None:
        obj = bpy.data.objects.get(self.trainer_name)
        if self._trainer_strip is None or obj is None or self.now is None:
            return
        self._trainer_strip.strip_time = action_local_frame(self._trainer_strip.action, self.now - self._t0,
                                                            self.fps, True)
        obj.update_tag(refresh={"TIME"})

    # ------------------------------------------------------------ the live loop

    def feed(self, t: float, positions: np.ndarray, states: np.ndarray | None = None) -> int:
        """One frame of the coached body (``positions (25, 3)`` world metres as the sensor labelled them,
        ``states (25,)``); returns repetitions so far. The coach restores the labels and weighs the
        joints by how well the sensor tracked them."""
        if self._t0 is None:
            self._t0 = t
        self.now = t
        return self.coach.push(t, positions, states)

    def update(self) -> None:
        self._update_trainer()

    @property
    def repetitions(self) -> int:
        return self.coach.repetitions

    @property
    def last(self) -> coach.RepScore | None:
        return self.coach.last

    @property
    def part_deviation(self) -> dict[str, float]:
        return self.coach.part_deviation

    @property
    def hint(self) -> str:
        return self.coach.hint

    def worst_parts(self, n: int = 3) -> list[tuple[str, float]]:
        """The ``n`` parts furthest from the trainer now, weighted parts first: ``[(part, degrees)]``."""
        weights = self.reference.part_weights()
        used = {p: d for p, d in self.part_deviation.items() if weights.get(p, 0.0) > 0.02}
        return sorted(used.items(), key=lambda kv: -kv[1])[:n]

    def status_lines(self) -> list[str]:
        last = self.last
        lines = [f"{self.reference.name}: {self.repetitions} repetition{'s' if self.repetitions != 1 else ''}"]
        if last is not None:
            lines.append(f"last repetition {last.score:.0f}/100")
        lines.append(self.hint)
        return lines

    def colours(self) -> np.ndarray:
        return bone_colours(self.part_deviation, self.reference.tolerance_deg)

    # ------------------------------------------------------------ report

    def summary(self) -> tuple[dict, np.ndarray, np.ndarray]:
        """``(score JSON, times (N,), angles (N, 15))`` of the whole live session, scored like ``score``."""
        ts, angles, confidence = self.coach.series()
        if len(ts) < 4:
            raise ConfigError("coach mode has not seen enough of the performer yet to report; exercise first")
        reps = coach.score_repetitions(self.reference, ts, angles, confidence)
        return coach.session_summary(self.reference, reps), ts, angles

    def save_report(self, folder: Path, *, take: Path | None = None) -> Path:
        summary, ts, angles = self.summary()
        return coach_report.save_session(Path(folder), self.reference, summary, ts, angles, take=take)

    def close(self) -> None:
        """Take the trainer's looping strip off and give it its Action back."""
        obj = bpy.data.objects.get(self.trainer_name) if self.trainer_name else None
        if obj is None or obj.animation_data is None or self._trainer_strip is None:
            return
        track = obj.animation_data.nla_tracks.get(TRAINER_TRACK)
        if track is not None:
            obj.animation_data.nla_tracks.remove(track)
        action, slot, use_nla = self._saved
        obj.animation_data.use_nla = use_nla
        anim.assign(obj, action, slot)
        self._trainer_strip = None


def latest_session(folder: Path) -> Path | None:
    sessions = coach_report.list_sessions(Path(folder))
    return sessions[-1] if sessions else None


__all__ = ["TRAINER_TRACK", "CoachLive", "bone_colours", "latest_session"]
