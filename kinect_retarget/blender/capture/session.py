"""The live capture session: reader → slots → pipeline → pose bones, and the take on disk (docs/DESIGN.md#capture).

``CaptureSession`` has no operator in it. The modal Start Capture operator
owns a window timer and calls ``tick()``; in background mode (tests, the
CLI) nothing ticks by itself, so callers tick the same session directly —
both paths run exactly the same code.

One ``tick()``:

1. drains every frame the reader client received since the last tick,
   without waiting;
2. writes each of them, raw, to the take when recording (slot bindings in
   the frame's ``meta`` whenever they change);
3. updates the body → slot binding for each frame in order, and follows each
   performer's own body when two people's tracking ids swap (``IdTracker``,
   the same rule ``bake`` applies to a whole take);
4. takes the newest body of each live slot, runs the per-performer pipeline
   for all of them (camera → world, relabel, turning filter, smoothing,
   retarget, root motion), writes the poses, then the IK hook;
5. updates the statistics and the send-stamp → pose-written latency samples.

Whatever else runs with a capture (action-driven slots, coach mode, teaching
a labelled take) is an extension (``capture.extensions``): the session calls
its ``on_start``/``on_frame``/``on_pose``/``on_tick``/``on_stop`` hooks and
never names what it does.
Faults never end a tick with a traceback. The reader's own (a restart, a
silence, rejected lines, a cap that cut or merged) are listed in ``faults``
by session time and shown in the sidebar; the reader client marks each gap
in the take (``meta["gap"]``, docs/FORMATS.md). A frame the pose maths cannot
take is skipped for that performer and counted (recording goes on); an
unexpected exception anywhere else in a tick stops the capture cleanly (the
take so far is kept) and raises one ``CaptureError`` sentence, which the
operator reports.
"""

from __future__ import annotations

import math
import sys
import time
import traceback
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Sequence

import bpy
import numpy as np

from ...core.coords import CameraPose, camera_pose_for, default_pose
from ...core.framing import GestureTrigger, framing_feedback
from ...core.plausibility import IdTracker
from ...core.skeleton import J, Frame, TakeHeader, canonical_from_joint_set
from ...core.slots import DEFAULT_RELEASE_AFTER, MAX_SLOTS, SlotBinder
from ...core.takeplan import lateral_position
from ...errors import ConfigError, KinectRetargetError, ReaderError, RigError
from ...io.krec import KrecWriter, frame_to_dict, new_take_path, recording_marker
from ..config import SlotConfig
from ..rig import anim
from ..rig import driver as backends
from . import reader

LATENCY_SAMPLES = 4096
FPS_WINDOW = 2.0  # seconds over which the status line's rates are averaged
HISTORY_FRAMES = 45  # newest canonical frames kept per slot for calibration (1.5 s at 30 fps)
SILENT_AFTER_S = 1.0  # no line from the reader for this long (session clock): the sidebar says so
FAULT_SHOW_S = 10.0  # how long (session clock) a fault stays listed in the sidebar


FAULT_WORDS = {"rejected": "lines from the reader rejected (malformed or hostile); the stream goes on",
               "rejected_by_reader": "messages rejected by the reader (malformed or hostile); the stream goes on",
               "bodies_cut": "bodies over the per-frame cap left out",
               "frames_merged": "frames over the output-rate cap merged",
               "gaps": "gap(s) in the stream, marked in the take",
               "watchdog": "silent reader(s) restarted by the watchdog"}


class CaptureError(KinectRetargetError):
    """Live capture stopped on something unexpected; the message is the one sentence the user sees."""


@dataclass
class SessionStats:
    """What the status line shows. Rates in frames/s over the last two seconds, latency in ms."""

    status: str = "stopped"
    fps_in: float = 0.0
    fps_applied: float = 0.0
    latency_ms: float = math.nan
    bodies: int = 0
    frames_received: int = 0
    frames_recorded: int = 0
    dropped: int = 0
    restarts: int = 0
    last_error: str = ""
    source_status: str = ""
    """What the reader's source found, e.g. which OSC sender it recognised."""
    silent_for: float = 0.0
    rejected: int = 0  # lines or messages refused: by the client, by the reader's source, commands
    bodies_cut: int = 0  # by the reader's bodies-per-frame cap
    frames_merged: int = 0  # by the reader's output-rate cap
    pose_errors: int = 0  # frames the pose maths could not take (skipped) or malformed bodies rejected (held)
    gaps: int = 0  # gaps marked in the stream (restarts, silences)

    def line(self) -> str:
        lat = "–" if not math.isfinite(self.latency_ms) else f"{self.latency_ms:.0f} ms"
        text = (f"{self.status}: {self.fps_in:.0f} fps in, {self.fps_applied:.0f} applied, {lat}, "
                f"{self.bodies} bod{'y' if self.bodies == 1 else 'ies'}, {self.dropped} dropped")
        return text + (f" — {self.last_error}" if self.last_error else "")

    def fault_counts(self) -> str:
        """The fault counters in one line for the sidebar's statistics."""
        return (f"{self.rejected} rejected, {self.bodies_cut} bodies cut, {self.frames_merged} merged, "
                f"{self.gaps} gaps, {self.restarts} restarts, {self.pose_errors} poses skipped")


class _Rate:
    """Events per second over a sliding window of ``FPS_WINDOW`` seconds."""

    def __init__(self):
        self._stamps: deque[float] = deque()

    def add(self, now: float, count: int = 1) -> None:
        for _ in range(count):
            self._stamps.append(now)

    def value(self, now: float) -> float:
        while self._stamps and now - self._stamps[0] > FPS_WINDOW:
            self._stamps.popleft()
        if len(self._stamps) < 2:
            return 0.0
        return len(self._stamps) / FPS_WINDOW


class _Performer:
    """One slot's live state: its armature, its pipeline and what it last showed."""

    def __init__(self, index: int, config: SlotConfig, header: TakeHeader, camera: CameraPose):
        self.index = index
        self.config = config
        obj = bpy.data.objects.get(config.armature)
        if obj is None or obj.type != "ARMATURE":
            raise RigError(f"performer {index + 1}: armature {config.armature!r} is not in this file; "
                           "pick it again in the Kinect sidebar")
        self.object_name = obj.name
        self.driver = backends.make_driver(obj, config, header, camera)
        self.raw_world: np.ndarray | None = None  # (25, 3) Blender world metres, for the overlay
        self.raw_states: np.ndarray | None = None
        self.muted: tuple | None = None
        self.history: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=HISTORY_FRAMES)
        self.ik = backends.make_live_ik(obj, self.driver, config) if config.use_ik else None

    def history_arrays(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The newest canonical camera-space frames of this slot's body: ``(positions (N, 25, 3), states (N, 25))``."""
        if not self.history:
            return None
        return np.stack([p for p, _ in self.history]), np.stack([s for _, s in self.history])

    @property
    def obj(self) -> bpy.types.Object | None:
        return bpy.data.objects.get(self.object_name)


class CaptureSession:
    """A live capture: one reader, up to six performer slots, an optional take being recorded.

    ``reader_args`` are the reader's command-line arguments after
    ``python -m kinect_retarget.reader`` (for example ``["--source", "replay",
    "--input", "take.krec", "--loop"]``); ``client`` may be given instead
    (an unstarted or started ``ReaderClient``). ``take_dir`` is where
    ``start_recording()`` puts new takes. ``hands_free`` lets a performer
    start and stop recording by holding a lasso hand for a second.
    ``extensions`` run with the capture (``capture.extensions.SessionExtension``
    hooks; ``capture.extensions.live_session`` adds the add-on's own).
    """

    def __init__(self, slots: Sequence[SlotConfig], *, reader_args: Sequence[str] | None = None,
                 client=None, python: str | None = None, take_dir: str | Path | None = None,
                 release_after: float = DEFAULT_RELEASE_AFTER, hands_free: bool = False,
                 clock: Callable[[], float] = time.monotonic, extensions: Sequence = (),
                 reader_env: dict | None = None, silence_restart: float | None = 10.0):
        if len(slots) > MAX_SLOTS:
            raise ConfigError(f"at most {MAX_SLOTS} performers, got {len(slots)}")
        if client is None and reader_args is None:
            raise ConfigError("a capture session needs reader arguments or a reader client")
        self.slot_configs = list(slots)
        self.reader_args = list(reader_args or [])
        self.python = python or sys.executable
        self.take_dir = Path(take_dir) if take_dir else None
        self.clock = clock
        self.reader_env = dict(reader_env or {})
        """Extra environment for the reader (the bridge token travels here, never on its command line)."""
        self.silence_restart = silence_restart
        self.faults: deque[tuple[float, str]] = deque(maxlen=64)
        """``(session time, sentence)`` of each fault seen (restart, silence, rejected lines, caps)."""
        self._silent_reported = False
        self._known: dict[str, int] = {}
        self._totals: dict[str, int] = {}
        self._pose_error_said = -math.inf
        self.binder = SlotBinder(len(self.slot_configs), release_after=release_after)
        self.ids = IdTracker(len(self.slot_configs))
        """Which slot's body each slot shows: ids that jumped between people are followed back."""
        self.client = client
        self.header: TakeHeader | None = None
        self.camera: CameraPose = default_pose()
        self.performers: list[_Performer] = []
        self.stats = SessionStats()
        self.feedback: dict[int, str] = {}  # slot → framing hint for the performer (too near, clipped…)
        self.latency_ms: deque[float] = deque(maxlen=LATENCY_SAMPLES)
        self.ik_hook: Callable[[_Performer, object], None] | None = None
        """Called per slot after its pose is written and its IK targets moved (``perf.ik``), with the result."""
        self.writer: KrecWriter | None = None
        self.take_path: Path | None = None
        self.paused = False
        self.hands_free = hands_free
        self._gestures = [None] * len(self.slot_configs)
        self._events: list[str] = []
        self._record_at: float | None = None
        self._rate_in, self._rate_applied = _Rate(), _Rate()
        self._last_meta: dict | None = None
        self._known_restarts = 0
        self._started = False
        self.extensions = list(extensions)

    # ------------------------------------------------------------ lifecycle

    @property
    def running(self) -> bool:
        return self._started

    @property
    def reader_failed(self) -> bool:
        """The reader is gone for good (refused to run, incompatible): capture should end."""
        return self.client is not None and reader.client_failed(self.client)

    def reader_error(self) -> str:
        """The reader's last error as the client knows it now (empty when there is none)."""
        if self.client is None:
            return self.stats.last_error
        return reader.client_info(self.client).get("last_error") or self.stats.last_error

    def start(self, *, wait: bool = True) -> None:
        """Start the reader, bind the armatures and mute their Actions once it has said hello.

        ``wait=True`` blocks until the reader's hello (tests, the CLI);
        ``wait=False`` returns at once and the first ticks finish the set-up, so
        a sensor SDK that takes seconds to open never freezes Blender's UI.
        """
        if self._started:
            return
        if self.client is None:
            self.client = reader.start_client(self.reader_args, python=self.python, env=self.reader_env,
                                              clock=self.clock, silence_restart=self.silence_restart)
        elif self.client.status == "idle":  # handed in but not started yet
            self.client.start()
        self._started = True
        self.stats.status = "starting the reader"
        if wait:
            try:
                self._finish_start(reader.client_header(self.client))
            except BaseException:
                self._abort_start()
                raise

    @property
    def ready(self) -> bool:
        """The reader said hello and the performers are bound (ticks pose them)."""
        return self.header is not None and self._started

    def _finish_start(self, header: TakeHeader) -> None:
        self.header = header
        self.camera = camera_pose_for(header)
        self.performers = [_Performer(i, c, header, self.camera) for i, c in enumerate(self.slot_configs)]
        for p in self.performers:
            p.muted = mute_action(p.obj)
            if getattr(p.driver, "setup_note", ""):  # e.g. a Rigify rig's limbs switched to FK for capture
                self._events.append(f"performer {p.index + 1} ({p.object_name}): {p.driver.setup_note}")
        started = []
        try:
            for ext in self.extensions:
                ext.on_start(self)
                started.append(ext)
        except BaseException:
            for ext in reversed(started):
                ext.on_stop(self)
            raise
        self.stats.status = "capturing"

    def _abort_start(self) -> None:
        if self.client is not None:
            self.client.close()
            self.client = None
        self.header = None
        self._started = False

    def _poll_start(self) -> bool:
        """During a non-blocking start: finish it when the hello is in; ``ReaderError`` when the reader gave up."""
        header = self.client.header
        if header is None:
            if reader.client_failed(self.client) or self.client.status in ("ended", "stopped"):
                error = self.reader_error() or "it stopped before saying hello"
                self._abort_start()
                raise ReaderError(f"the reader did not start: {error}")
            return False
        try:
            self._finish_start(header)
        except BaseException:
            self._abort_start()
            raise
        return True

    def stop(self, reason: str = "") -> Path | None:
        """End the capture: close the take and the reader, give the rigs their Actions back.

        Returns the take's path when one was being recorded. Safe to call twice.
        """
        for ext in self.extensions:  # first: e.g. a labelled take being taught is closed and listed
            ext.on_stop(self)
        take = self.stop_recording()
        if self.client is not None:
            try:
                self.client.close()
            finally:
                self.client = None
        for p in self.performers:
            if p.obj is not None and p.muted is not None:
                restore_action(p.obj, p.muted)
            p.muted = None
        self._started = False
        self.stats.status = "stopped" + (f" ({reason})" if reason else "")
        return take

    def add_event(self, text: str) -> None:
        """A message for the user (the sidebar and the CLI show ``take_events()``)."""
        self._events.append(text)

    def take_events(self) -> list[str]:
        """Messages for the user since the last call (reader restarts, recording started by gesture…)."""
        out, self._events = self._events, []
        return out

    # ------------------------------------------------------------ recording

    def schedule_recording(self, delay_s: float = 0.0) -> None:
        """Start recording after a countdown of ``delay_s`` seconds (0 = now)."""
        if self.header is None:
            raise ConfigError("start the capture before recording")
        if delay_s <= 0:
            self.start_recording()
        else:
            self._record_at = self.clock() + delay_s

    @property
    def countdown_active(self) -> bool:
        return self._record_at is not None

    def countdown_left(self) -> float:
        return 0.0 if self._record_at is None else max(0.0, self._record_at - self.clock())

    def start_recording(self, path: str | Path | None = None) -> Path:
        """Begin writing every received frame to a new take; returns its path."""
        self._record_at = None
        if self.writer is not None:
            return self.take_path
        if self.header is None:
            raise ConfigError("start the capture before recording")
        if path is None:
            if self.take_dir is None:
                raise ConfigError("no take folder set; choose one in the add-on preferences")
            path = new_take_path(self.take_dir)
        header = TakeHeader(**{**self.header.__dict__})
        header.meta = {**(header.meta or {}), "slots": self._slot_meta(), "recorded_by": "kinect_retarget"}
        self.take_path = Path(path)
        self.writer = KrecWriter(self.take_path, header)
        recording_marker(self.take_path).touch()
        self._last_meta = None
        return self.take_path

    def stop_recording(self) -> Path | None:
        """Close the take (fsynced); returns its path, None when nothing was recording."""
        self._record_at = None
        if self.writer is None:
            return None
        self.writer.close()
        self.writer = None
        marker = recording_marker(self.take_path)
        if marker.exists():
            marker.unlink()
        return self.take_path

    @property
    def recording(self) -> bool:
        return self.writer is not None

    def _slot_meta(self) -> list[dict]:
        return [{"slot": i, "armature": c.armature, "preset": c.preset, "mirror": c.mirror}
                for i, c in enumerate(self.slot_configs)]

    # ------------------------------------------------------------ the tick

    def tick(self) -> int:
        """Drain, record, bind, retarget and pose; returns how many performers were posed this tick.

        Never a traceback: an unexpected exception stops the capture (the take is kept) and becomes
        one ``CaptureError`` sentence; the project's own errors are raised as they are.
        """
        if not self._started:
            return 0
        try:
            return self._tick()
        except KinectRetargetError:
            raise
        except Exception as e:
            traceback.print_exc()  # the details, for a bug report, on the console only
            take = self.take_path if self.writer is not None else None
            sentence = (f"capture stopped after an unexpected {type(e).__name__} ({e})"
                        + (f"; the take so far is kept in {take.name}" if take is not None else ""))
            try:
                self.stop(sentence)
            except Exception:  # even a failing stop (a full disk) must not hide the first error
                traceback.print_exc()
                self._started = False
            self.stats.last_error = sentence
            raise CaptureError(sentence) from None

    def fault_lines(self) -> list[str]:
        """The faults of the last ``FAULT_SHOW_S`` seconds of session time, oldest first, for the sidebar."""
        now = self.clock()
        return [text for t, text in self.faults if now - t <= FAULT_SHOW_S]

    def _fault(self, text: str) -> None:
        self.faults.append((self.clock(), text))
        self._events.append(text)

    def _tick(self) -> int:
        if self.header is None and not self._poll_start():
            return 0
        now = self.clock()
        if self._record_at is not None and now >= self._record_at:
            self.start_recording()
            self._events.append(f"recording to {self.take_path.name}")
        frames = self.client.drain()
        self._watch_reader()
        if frames:
            self._rate_in.add(now, len(frames))
            self.stats.frames_received += len(frames)
        newest: dict[int, tuple[Frame, object]] = {}
        for frame in frames:
            update = self.binder.update(frame.t, [(b.id, lateral_position(b, self.header)) for b in frame.bodies])
            by_id = {b.id: b for b in frame.bodies}
            canonical = self._canonical(update.live.values(), by_id)
            live = self._untangle(update, canonical)
            if self.writer is not None:
                self._record(frame)
            for slot, body_id in live.items():
                newest[slot] = (frame, by_id[body_id])
                if body_id in canonical:  # every received frame, not only a tick's newest: calibration reads it
                    self.performers[slot].history.append(canonical[body_id])
            if self.hands_free:
                self._gesture(frame, live, by_id)
            for ext in self.extensions:
                ext.on_frame(self, frame, live, by_id)
        if frames:
            self.stats.bodies = len(frames[-1].bodies)
        posed = 0 if self.paused else self._apply_safely(newest)
        for ext in self.extensions:
            ext.on_tick(self)
        if posed:
            self._rate_applied.add(now)
        self.stats.fps_in = self._rate_in.value(now)
        self.stats.fps_applied = self._rate_applied.value(now)
        return posed

    def _canonical(self, body_ids, by_id: dict) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The canonical camera-space ``(positions, states)`` of each named body, once per frame; a body the
        pose maths cannot take is left out (``_apply_safely`` skips and counts it)."""
        out = {}
        for body_id in body_ids:
            body = by_id[body_id]
            try:
                out[body_id] = canonical_from_joint_set(body.positions, body.states, self.header.joint_set)
            except Exception:
                continue
        return out

    def _untangle(self, update, canonical: dict) -> dict[int, str]:
        """The body each live slot shows this frame: its bound id's, unless two people's ids swapped
        (``core.plausibility.IdTracker`` on the slots' pelvises), when each slot keeps its performer."""
        for slot in (*update.bound, *update.released):
            self.ids.forget(slot)  # a new body on the slot: nothing to follow back
        pelvises = np.full((self.binder.n_slots, 3), np.nan)
        for slot, body_id in update.live.items():
            if body_id in canonical:
                pelvises[slot] = canonical[body_id][0][J["SpineBase"]]
        swaps = self.ids.swaps
        order = self.ids.update(pelvises)
        if self.ids.swaps > swaps:
            crossed = [k + 1 for k, src in enumerate(order) if src != k]
            self._fault(f"tracking ids swapped between performers {' and '.join(map(str, crossed)) or '…'}; "
                        "each character keeps following its own performer")
        return {slot: update.live[src] for slot, src in enumerate(order) if src in update.live}

    def slot_body_ids(self) -> list[str | None]:
        """The tracking id each slot shows (its bound id, or the one its performer's body swapped to)."""
        bound = self.binder.body_ids()
        return [bound[src] for src in self.ids.order]

    def _record(self, frame: Frame) -> None:
        d = frame_to_dict(frame)
        meta = {str(i): b for i, b in enumerate(self.slot_body_ids()) if b is not None}
        if meta != self._last_meta:
            d["meta"] = {**(d.get("meta") or {}), "slots": meta}
            self._last_meta = meta
        self.writer.write_dict(d)
        self.stats.frames_recorded += 1

    def world_body(self, body) -> tuple[np.ndarray, np.ndarray]:
        """A received body as canonical Blender-world ``(positions (25, 3), states (25,))``."""
        positions, states = canonical_from_joint_set(body.positions, body.states, self.header.joint_set)
        return self.camera.apply(positions, states)

    def joint_colours(self, slot: int) -> np.ndarray | None:
        """Colours ``(25, 4)`` an extension wants the overlay to draw ``slot``'s skeleton in, or None."""
        for ext in self.extensions:
            colours = ext.joint_colours(self, slot)
            if colours is not None:
                return colours
        return None

    def _gesture(self, frame: Frame, live: dict[int, str], by_id: dict) -> None:
        for slot, body_id in live.items():
            trigger = self._gestures[slot] = self._gestures[slot] or GestureTrigger()
            if trigger.update(frame.t, by_id[body_id].hands):
                if self.recording or self.countdown_active:
                    take = self.stop_recording()
                    self._events.append(f"recording stopped by performer {slot + 1}'s gesture: {take}")
                else:
                    self.start_recording()
                    self._events.append(f"recording started by performer {slot + 1}'s gesture")

    def _apply_safely(self, newest: dict[int, tuple[Frame, object]]) -> int:
        """``_apply``, with a frame the pose maths cannot take skipped and counted (the take has it
        already, raw). When all performers together fail, each is tried alone, so one performer's
        bad body never stills the others."""
        try:
            return self._apply(newest)
        except KinectRetargetError:
            raise
        except Exception as e:
            if len(newest) == 1:
                self._pose_failed(next(iter(newest)), e)
                return 0
        posed = 0
        for slot in sorted(newest):
            try:
                posed += self._apply({slot: newest[slot]})
            except KinectRetargetError:
                raise
            except Exception as e:
                self._pose_failed(slot, e)
        return posed

    def _pose_failed(self, slot: int, error: Exception) -> None:
        self._pose_error(f"performer {slot + 1}: a frame could not be posed ({type(error).__name__}: {error}); "
                         "skipped, the take keeps it")

    def _pose_rejected(self, slot: int, reason: str) -> None:
        self._pose_error(f"performer {slot + 1}: a malformed body was rejected ({reason}); the pose holds, "
                         "the take keeps it")

    def _pose_error(self, sentence: str) -> None:
        """Count a frame that was not posed; say so in one sentence a second at most, however many frames."""
        self.stats.pose_errors += 1
        now = self.clock()
        if now - self._pose_error_said >= 1.0:
            self._pose_error_said = now
            self._fault(sentence)

    def _apply(self, newest: dict[int, tuple[Frame, object]]) -> int:
        if not newest:
            return 0
        slots = sorted(newest)
        js = self.header.joint_set
        positions = np.empty((len(slots), 25, 3))
        states = np.empty((len(slots), 25), dtype=np.int8)
        times = np.empty(len(slots))
        faces: list[float | None] = []
        for k, slot in enumerate(slots):
            frame, body = newest[slot]
            positions[k], states[k] = canonical_from_joint_set(body.positions, body.states, js)
            times[k] = frame.t
            faces.append(body.face_yaw)
        claimed = {slot for ext in self.extensions for slot in ext.claimed_slots()}  # e.g. slots playing Actions
        posed = [k for k, s in enumerate(slots) if s not in claimed]
        results = [None] * len(slots)
        if posed:
            out = backends.run_drivers([self.performers[slots[k]].driver for k in posed], times[posed],
                                       positions[posed], states[posed], [faces[k] for k in posed])
            for k, r in zip(posed, out):
                results[k] = r
                if getattr(r, "rejected", None):  # a malformed body: the pipeline held the pose
                    self._pose_rejected(slots[k], r.rejected)
        for ext in self.extensions:
            ext.on_pose(self)
        for k, slot in enumerate(slots):
            perf = self.performers[slot]
            obj = perf.obj
            if obj is None:
                continue
            if results[k] is not None:
                backends.write_pose(obj, perf.driver, results[k])
                if perf.ik is not None:
                    perf.ik.update(times[k], results[k], newest[slot][1].hands)
                if self.ik_hook is not None:
                    self.ik_hook(perf, results[k])  # anything else that follows the pose (extra IK, props)
            written = time.time()  # this slot's pose and IK targets are written: its latency ends here
            sent = newest[slot][0].sent
            if sent is not None:
                self.latency_ms.append((written - sent) * 1000.0)
            perf.raw_world, perf.raw_states = self.camera.apply(positions[k], states[k])
            hint = framing_feedback(positions[k], states[k], clipped=newest[slot][1].clipped,
                                    space=self.header.space)
            if hint:
                self.feedback[slot] = f"performer {slot + 1}: {hint}"
            else:
                self.feedback.pop(slot, None)
        if self.latency_ms:
            self.stats.latency_ms = self.latency_ms[-1]
        return len(slots)

    def _watch_reader(self) -> None:
        silent = reader.client_watchdog(self.client)  # restarts a reader silent for too long
        info = reader.client_info(self.client)
        self.stats.dropped = info.get("dropped", 0)
        restarts = info.get("restarts", 0)
        error = info.get("last_error") or ""
        if restarts > self._known_restarts:
            self._known_restarts = restarts
            self.stats.restarts = restarts
            self._fault(f"the reader stopped and is being restarted: {error or 'no reason given'}")
        self.stats.last_error = error
        self.stats.source_status = info.get("source_status") or ""
        self._count_faults(info)
        self.stats.silent_for = silent
        if silent < SILENT_AFTER_S:
            self._silent_reported = False
        elif not self._silent_reported:
            self._silent_reported = True
            self._fault("the reader went silent (no line for 1 s): a hung driver or a stopped process?")
        state = info.get("status")
        recording = ", recording" if self.writer is not None else ""
        if state in ("restarting", "failed", "ended", "stopped"):
            self.stats.status = "reader " + state
        elif silent >= SILENT_AFTER_S:
            self.stats.status = f"reader silent for {silent:.0f} s{recording}"
        else:
            self.stats.status = "capturing" + (" (paused)" if self.paused else "") + recording

    def _count_faults(self, info: dict) -> None:
        """The client's and the reader's counters into the statistics; each rise is a listed fault.
        (The reader's own counters start from 0 again when it restarts; the totals here go on.)"""
        reader = info.get("reader_status") or {}
        caps = reader.get("caps") or {}
        source = reader.get("source") or {}
        now = {"rejected": info.get("rejected", 0),
               "rejected_by_reader": int(source.get("rejected", 0) or 0) + int(reader.get("rejected_commands", 0) or 0),
               "bodies_cut": int(caps.get("bodies_cut", 0) or 0), "frames_merged": int(caps.get("frames_merged", 0) or 0),
               "gaps": info.get("gaps", 0), "watchdog": info.get("watchdog_restarts", 0)}
        for key, value in now.items():
            known = self._known.get(key, 0)
            rise = value - known if value >= known else value
            if rise > 0:
                self._totals[key] = self._totals.get(key, 0) + rise
                self._fault(f"{rise} {FAULT_WORDS[key]}")
            self._known[key] = value
        self.stats.rejected = self._totals.get("rejected", 0) + self._totals.get("rejected_by_reader", 0)
        self.stats.bodies_cut = self._totals.get("bodies_cut", 0)
        self.stats.frames_merged = self._totals.get("frames_merged", 0)
        self.stats.gaps = self._totals.get("gaps", 0)

    # ------------------------------------------------------------ measurements

    def latency_percentiles(self) -> dict[str, float]:
        """``{"latency_ms_p50": …, "latency_ms_p95": …}`` from the reader's send stamp to the pose written."""
        if not self.latency_ms:
            return {"latency_ms_p50": math.nan, "latency_ms_p95": math.nan}
        a = np.asarray(self.latency_ms)
        return {"latency_ms_p50": float(np.percentile(a, 50)), "latency_ms_p95": float(np.percentile(a, 95))}


def mute_action(obj) -> tuple | None:
    """Take ``obj``'s Action off while live capture drives it; returns what ``restore_action`` needs."""
    if obj is None or obj.animation_data is None:
        return None
    action, slot = anim.active(obj)
    ad = obj.animation_data
    saved = (action, slot, ad.use_nla)
    ad.action = None
    ad.use_nla = False
    return saved


def restore_action(obj, saved: tuple) -> None:
    """Give ``obj`` back the Action ``mute_action`` took off."""
    action, slot, use_nla = saved
    ad = obj.animation_data or obj.animation_data_create()
    ad.use_nla = use_nla
    if action is not None:
        anim.assign(obj, action, slot)


# ---------------------------------------------------------------- the one live session

_active: CaptureSession | None = None
_last_failure = ""


def active_session() -> CaptureSession | None:
    """The running capture, if any (there is at most one)."""
    return _active


def set_active(session: CaptureSession | None) -> None:
    global _active, _last_failure
    _active = session
    if session is not None:
        _last_failure = ""


def last_failure() -> str:
    """Why the last capture stopped on an error (the sidebar keeps saying it until the next start)."""
    return _last_failure


def fail_active(sentence: str) -> Path | None:
    """Stop the running capture because of an error, keeping ``sentence`` for the sidebar."""
    global _last_failure
    _last_failure = sentence
    return stop_active(sentence)


def stop_active(reason: str = "") -> Path | None:
    """Stop the running capture (file load, add-on disable); returns the take it was recording."""
    global _active
    session, _active = _active, None
    if session is None:
        return None
    return session.stop(reason)


__all__ = ["SessionStats", "CaptureSession", "CaptureError", "last_failure", "fail_active", "mute_action",
           "restore_action", "active_session", "set_active", "stop_active", "HISTORY_FRAMES"]
