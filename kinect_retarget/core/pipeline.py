"""One performer's chain from sensor body to character pose: the single place the order of the stages lives.

camera → world (``core.coords.CameraPose``) → back-facing relabel and turning
turning filter (``core.turning``) on the unsmoothed relabelled body, jitter
smoothing (``core.smoothing``) of the relabelled body → retarget
(``core.retarget``) → root motion (``core.rootmotion``). Used by the bake
command (``run`` over a whole take, retarget batched over every frame) and by
the live capture session (``step`` a frame at a time); ``process_many``
batches several performers on the same rig into one retarget call.

docs/DESIGN.md#the-chain: the relabel comes before any temporal filter, so smoothing never
blends a swapped frame with an unswapped one; the relabel decides on the
unsmoothed body. The turning filter reads the unsmoothed relabelled body too
(it has its own still-performer compensation, and a position smoother's lag
in front of it costs yaw accuracy); ``PipelineSettings.turning_on_smoothed``
feeds it the smoothed body as docs/DESIGN.md#the-chain draws it (trade-off measured in
docs/EVALUATION.md "Order of the chain"). docs/DESIGN.md#yaw: captured
directions are turned by ``filtered − raw`` pelvis yaw (raw = the smoothed
body's hip line) into character space. With ``torso_drive="chest"`` the chest
(shoulder-region) yaw of ``core.chest_yaw`` drives the upper body: the shoulders
are placed by the corrected chest frame before the retarget, so the spine
(``core.retarget``: the twist spread over the spine chain) and the arms start
from them (docs/DESIGN.md#torso-drive). With ``face_drive`` and a source that gives
a face yaw, the neck and head twist by the face yaw relative to the chest
(``core.face_drive``); without one nothing changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from ..errors import ConfigError
from .chest_yaw import ChestYawEstimator, ChestYawSettings, place_shoulders
from .coords import CameraPose, line_yaw_deg, wrap_deg
from .face_drive import FaceDrive
from .plausibility import PlausibilityGate, malformed_reason
from .retarget import RetargetRig, retarget_frames
from .rootmotion import FootGround, RootMotion, RootMotionSettings, root_rig_for
from .skeleton import J, NUM_JOINTS, TRACKED
from .smoothing import make_smoother
from .steps import drain
from .turning import TurningFilter, TurningSettings, line_yaw

TORSO_DRIVES = ("chest", "pelvis")
"""``PipelineSettings.torso_drive``: ``"chest"`` — the filtered pelvis yaw turns the body and the chest-yaw
estimate places the shoulders (the spine chain shares the chest-minus-pelvis twist, the arms start from
those shoulders); ``"pelvis"`` — the pelvis yaw turns everything and the chest's twist comes from the
Kinect shoulders as measured."""

HIPS = (J["HipLeft"], J["HipRight"])


def region_drives(torso_drive: str, face_drive: bool) -> tuple[str, ...]:
    """Which body region drives which bones, one line each, for the sidebar (docs/DESIGN.md#torso-drive)."""
    if torso_drive == "chest":
        lines = ["pelvis: hips", "chest: spine"]
    else:
        lines = ["pelvis: hips and spine", "chest: as the shoulders measure"]
    lines.append("face: neck + head (when the sensor gives it)" if face_drive else "face: off (head follows chest)")
    return tuple(lines)


def hip_line_yaw_deg(positions: np.ndarray, pair: tuple[int, int] = HIPS) -> np.ndarray:
    """Yaw (degrees, docs/DESIGN.md#yaw) of the hip line ``HipLeft − HipRight`` of ``positions (..., 25, 3)`` world.

    0 when the line points along +X (the body faces −Y); NaN where a hip is missing.
    ``pair`` picks other (left, right) rows.
    """
    return line_yaw_deg(positions[..., pair[0], :], positions[..., pair[1], :])


@dataclass
class PipelineSettings:
    """Settings of one performer's chain.

    ``use_filter``: turning filter and back-facing relabel (else the raw hip-line yaw);
    ``turning``: ``core.turning.TurningSettings`` or None for its defaults (``swaps`` is
    set from the source); ``smoothing``: ``"none"``, ``"holt"`` or ``"one_euro"`` with
    ``smoothing_params``; ``use_root``: write root motion; ``missing``: ``"hold"`` or
    ``"rest"`` for bones whose joints are lost; ``min_state``: the lowest joint state used.
    ``plausibility``: the per-frame plausibility gate (``core.plausibility``) holds implausible joints
    before anything uses them (malformed bodies are rejected whether or not it is on).
    ``turning_on_smoothed``: feed the turning filter the smoothed body (docs/DESIGN.md#the-chain drawing) instead
    of the unsmoothed relabelled one (the default: the smoother's lag cannot delay the yaw, which
    is 2-4x more accurate on the simulated turning takes; the price is a slightly noisier root on
    one real take; both measured in docs/EVALUATION.md "Order of the chain").
    ``torso_drive``: which region drives the upper body (:data:`TORSO_DRIVES`; needs ``use_filter``;
    docs/EVALUATION.md §2a measures both); ``chest_yaw``: the chest-yaw estimator's settings.
    ``face_drive``: when the source gives a face yaw (``Body.face_yaw``), the neck and head twist by it
    relative to the chest (``core.face_drive``; no effect on a source without one).
    """

    use_filter: bool = True
    turning: TurningSettings | None = None
    smoothing: str = "none"
    smoothing_params: dict = field(default_factory=dict)
    use_root: bool = True
    root: RootMotionSettings = field(default_factory=RootMotionSettings)
    missing: str = "hold"
    min_state: int = 1
    swaps_when_back_facing: bool = True
    calibration_frames: int = 30
    turning_on_smoothed: bool = False
    plausibility: bool = True
    torso_drive: str = "chest"
    chest_yaw: ChestYawSettings | None = None
    face_drive: bool = True

    def __post_init__(self):
        if self.torso_drive not in TORSO_DRIVES:
            raise ConfigError(f"torso drive must be one of {', '.join(TORSO_DRIVES)}, got {self.torso_drive!r}")


@dataclass
class FrameResult:
    """One frame of one performer: ``quats (B, 4)`` local rotations, ``root_location (3,)`` (None
    without root motion), ``yaw_deg`` the facing given to the root, ``joints (25, 3)`` and
    ``states (25,)`` the canonical body in Blender world before smoothing/filtering;
    ``filtered_joints``/``filtered_states`` after relabel and smoothing, and
    ``yaw_correction_deg`` the turn into character space (what IK targets use); ``rejected``: why
    the body was malformed (it was treated as absent), else None; ``chest_yaw_deg`` the chest yaw
    the character's shoulders were placed at (character space; None without the chest drive);
    ``head_twist_deg`` the twist the face gave the neck and head relative to the chest (0 without a face yaw)."""

    quats: np.ndarray
    root_location: np.ndarray | None
    yaw_deg: float
    joints: np.ndarray
    states: np.ndarray
    filtered_joints: np.ndarray | None = None
    filtered_states: np.ndarray | None = None
    yaw_correction_deg: float = 0.0
    rejected: str | None = None
    chest_yaw_deg: float | None = None
    head_twist_deg: float = 0.0


@dataclass
class TakeResult:
    """A whole take of one performer: ``quats (F, B, 4)``, ``root_location (F, 3)`` or None,
    ``yaw_deg (F,)``, ``input_joints (F, 25, 3)`` / ``input_states (F, 25)`` (world, before
    smoothing/filtering), ``valid (F, M)`` mapped bones driven per frame, ``yaw_correction_deg (F,)``
    the filtered − raw yaw that turned captured directions into character space,
    ``filtered_joints (F, 25, 3)`` / ``filtered_states (F, 25)`` the body after relabel and
    smoothing (world, before the turn into character space: what IK targets are made from; with the chest
    drive the shoulders are where it placed them), ``chest_yaw_deg (F,)`` the chest yaw the character's
    shoulders were placed at (character space; NaN where the chest drive did not place them),
    ``head_twist_deg (F,)`` the face's twist of the neck and head relative to the chest (0 without a face yaw)."""

    time: np.ndarray
    quats: np.ndarray
    root_location: np.ndarray | None
    yaw_deg: np.ndarray
    input_joints: np.ndarray
    input_states: np.ndarray
    valid: np.ndarray
    yaw_correction_deg: np.ndarray | None = None
    filtered_joints: np.ndarray | None = None
    filtered_states: np.ndarray | None = None
    chest_yaw_deg: np.ndarray | None = None
    head_twist_deg: np.ndarray | None = None


class PerformerPipeline:
    """One performer on one rig. ``camera``: camera → world (None: input already in Blender world).

    Every frame goes camera → world → plausibility gate (``core.plausibility``: malformed bodies
    become absent, implausible joints are held) → the stages below. ``message`` is one line for
    the sidebar and the bake log: the performer measurement when its evidence disagreed, and what
    the gate held or rejected ('' when there is nothing to say).
    """

    def __init__(self, rig: RetargetRig, settings: PipelineSettings | None = None, *,
                 camera: CameraPose | None = None):
        self.rig = rig
        self.settings = settings or PipelineSettings()
        if self.settings.missing not in ("hold", "rest"):
            raise ConfigError(f"missing-joint policy must be 'hold' or 'rest', got {self.settings.missing!r}")
        self.camera = camera
        root_rig = root_rig_for(rig) if self.settings.use_root else None
        self.root = None if root_rig is None else RootMotion(root_rig, self.settings.root, FootGround(rig, root_rig))
        self.reset()

    # ------------------------------------------------------------ stages
    def reset(self) -> None:
        """Forget all per-performer state (filter, smoother, held bones, root calibration)."""
        s = self.settings
        self.turning = None
        if s.use_filter:
            base = s.turning or TurningSettings()
            self.turning = TurningFilter(replace(base, swaps=bool(s.swaps_when_back_facing)))
        self.chest = ChestYawEstimator(s.chest_yaw) if s.use_filter and s.torso_drive == "chest" else None
        self.chest_yaw_deg: float | None = None  # the last chest yaw given to the character (world)
        self.face = FaceDrive() if s.face_drive else None
        self.head_twist_deg = 0.0  # the last twist the face gave the neck and head
        self.smoother = make_smoother(s.smoothing, **dict(s.smoothing_params))
        self._last_basis: np.ndarray | None = None
        self._calib: list[tuple[np.ndarray, np.ndarray]] = []
        self._raw_unwrapped: float | None = None
        self.gate = PlausibilityGate(enabled=s.plausibility)
        if self.root is not None:
            self.root.origin = None
            self.root._last = None
            self.root._last_low = None
            self.root.measurement = None

    @property
    def message(self) -> str:
        """One line for the user: measurement disagreements and the gate's holds ('' when none)."""
        parts = [] if self.root is None else [self.root.message]
        parts.append(self.gate.summary())
        return "; ".join(p for p in parts if p)

    def gate_frame(self, t: float, world: np.ndarray, wst: np.ndarray) -> tuple[np.ndarray, np.ndarray, str | None]:
        """The plausibility gate on one world frame: ``(positions, states, rejected reason or None)``."""
        res = self.gate.update(t, world, wst)
        return res.positions, res.states, res.rejected

    def to_world(self, positions: np.ndarray, states: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Canonical camera-space body ``(..., 25, 3)`` to Blender world (identity without a camera)."""
        try:
            p = np.asarray(positions, dtype=np.float64)
        except (TypeError, ValueError):
            raise ConfigError("pipeline: joint positions are not numbers") from None
        st = (np.where(np.isfinite(p).all(-1), TRACKED, 0).astype(np.int8) if states is None
              else np.asarray(states, dtype=np.int8))
        if p.shape[-2:] != (NUM_JOINTS, 3):
            raise ConfigError(f"pipeline: expected canonical positions (..., {NUM_JOINTS}, 3), got {p.shape}")
        if self.camera is None:
            return p.copy(), st.copy()
        return self.camera.apply(p, st)

    def _filter_one(self, t: float, p: np.ndarray, st: np.ndarray, face_deg: float | None = None,
                    relabelled: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, float, float]:
        """Relabel → turning filter, and relabel → smooth, for one world frame.

        The relabel decides on the unsmoothed body; the jitter smoother runs on the relabelled
        positions (per anatomical joint, docs/DESIGN.md#the-chain); the turning filter reads the unsmoothed
        relabelled body, or the smoothed one with ``turning_on_smoothed=True``. The correction into
        character space is measured on the smoothed body it is applied to. ``face_deg`` the face yaw
        in world (None: none) sets ``head_twist_deg`` against the chest yaw in character space (the
        chest drive's, else the body's shoulder line). ``relabelled``: the relabel's answer for this frame when
        the caller has it (``TurningFilter.relabel_take``).
        Returns ``(smoothed positions, states, yaw_deg, correction_deg)``.
        """
        res = None
        chest = None
        if self.turning is not None:
            p, st = self.turning.relabel(t, p, st) if relabelled is None else relabelled
            if not self.settings.turning_on_smoothed:
                res = self.turning.update(t, p, st)
                if self.chest is not None:
                    chest = self.chest.update(p, st, self.turning.frontal_widths()[0], res.chest_yaw_deg, res.yaw_deg)
        p = np.asarray(self.smoother.update(t, p, st), dtype=np.float64)
        if self.turning is not None and res is None:
            res = self.turning.update(t, p, st)
            if self.chest is not None:
                chest = self.chest.update(p, st, self.turning.frontal_widths()[0], res.chest_yaw_deg, res.yaw_deg)
        raw = line_yaw(p, HIPS)  # hip_line_yaw_deg of one frame, on Python floats
        if math.isfinite(raw):
            ref = self._raw_unwrapped
            self._raw_unwrapped = raw if ref is None else ref + float(wrap_deg(raw - ref))
        raw_u = self._raw_unwrapped if self._raw_unwrapped is not None else 0.0
        if res is None:
            self._face_one(t, face_deg, None, p, 0.0)
            return p, st, raw_u, 0.0
        yaw = float(res.yaw_deg)
        corr = float(wrap_deg(yaw - raw_u))
        self.chest_yaw_deg = chest
        if chest is not None:  # the shoulders at the chest yaw in character space, i.e. chest − corr here
            # The measured horizontal width (not the calibrated frontal one): the upper arms keep their
            # direction within 1° of the unplaced ones (docs/EVALUATION.md §2a).
            (lx, ly), (rx, ry) = p[J["ShoulderLeft"], :2].tolist(), p[J["ShoulderRight"], :2].tolist()
            width = float(np.hypot(lx - rx, ly - ry))  # np.hypot (not math.hypot: its bits differ) on floats
            p = place_shoulders(p, chest - corr, width)
        self._face_one(t, face_deg, chest, p, corr)
        return p, st, yaw, corr

    def _face_one(self, t: float, face_deg: float | None, chest: float | None, p: np.ndarray, corr: float) -> None:
        """``head_twist_deg`` for this frame: the face yaw turned into character space (``+ corr``) against the
        chest yaw there (``chest``, else the shoulder line of ``p`` turned by ``corr``)."""
        if self.face is None:
            return
        if chest is None and face_deg is not None:
            chest = float(line_yaw_deg(p[J["ShoulderLeft"]], p[J["ShoulderRight"]])) + corr
        self.head_twist_deg = self.face.update(t, None if face_deg is None else face_deg + corr, chest)

    def face_world(self, face_yaw) -> np.ndarray | float | None:
        """The source's face yaw (degrees, the sensor's frame; None/NaN: none) in world, by the camera pose."""
        if face_yaw is None:
            return None
        return face_yaw if self.camera is None else self.camera.world_yaw_deg(face_yaw)

    # ------------------------------------------------------------ live
    def step(self, t: float, positions: np.ndarray, states: np.ndarray | None = None, *,
             face_yaw: float | None = None) -> FrameResult:
        """One frame ``positions (25, 3)`` (the take's space), ``states (25,)``, ``face_yaw`` (degrees, the
        sensor's frame, ``Body.face_yaw``; None: none) → the pose.

        A malformed body (``core.plausibility.malformed_reason``) never reaches the maths: it is
        handled as an absent body (the pose holds) and ``FrameResult.rejected`` says why."""
        world, wst, rejected = self._world_or_absent(positions, states)
        g, gst, reason = self.gate_frame(float(t), world, wst)
        rejected = rejected or reason
        p, st, yaw, corr = self._filter_one(float(t), g, gst, self.face_world(face_yaw))
        res = retarget_frames(self.rig, p[None, None], st[None, None], yaw_correction=np.radians([[corr]]),
                              missing=self.settings.missing, min_state=self.settings.min_state,
                              initial=self._last_basis, head_twist=self._head_twist([self.head_twist_deg]))
        self._last_basis = res.local[:, 0][:, self.rig.mapped]
        loc = None
        if self.root is not None:
            loc = self._root_live(p, st, res.local[0, 0])
        return FrameResult(res.local[0, 0], loc, yaw, world, wst, p, st, corr, rejected, self.chest_yaw_deg,
                           self.head_twist_deg)

    @staticmethod
    def _head_twist(twist_deg) -> np.ndarray | None:
        """``retarget_frames``' ``head_twist`` (radians) from degrees; None when all are 0 (nothing to turn)."""
        twist = np.asarray(twist_deg, dtype=np.float64)
        return np.radians(twist) if np.any(twist != 0.0) else None

    def _world_or_absent(self, positions, states) -> tuple[np.ndarray, np.ndarray, str | None]:
        """``to_world`` for one frame, or an absent body and the reason when the input is malformed."""
        if states is None:
            try:
                states = np.isfinite(np.asarray(positions, dtype=np.float64)).all(-1).astype(np.int8) * TRACKED
            except (TypeError, ValueError):
                states = None
        reason = malformed_reason(positions, states)
        if reason is None:
            try:
                world, wst = self.to_world(positions, states)
            except (ConfigError, ValueError, TypeError) as e:
                reason = str(e)
        if reason is not None:
            self.gate.rejected += 1
            self.gate.last_rejection = reason
            return np.full((NUM_JOINTS, 3), np.nan), np.zeros(NUM_JOINTS, dtype=np.int8), reason
        return world, wst, None

    def _root_live(self, p: np.ndarray, st: np.ndarray, quats: np.ndarray | None = None) -> np.ndarray:
        s = self.settings
        if len(self._calib) < s.calibration_frames:
            self._calib.append((p, st))
            try:
                joints = np.stack([c[0] for c in self._calib])
                states = np.stack([c[1] for c in self._calib])
                origin = self.root.origin if len(self._calib) > 1 else None
                self.root.calibrate(joints, states, origin=origin)
            except ConfigError:
                pass  # no pelvis and ankle seen yet: keep the defaults
        if self.root.origin is None:
            self.root.origin = p[J["SpineBase"]].copy() if np.isfinite(p[J["SpineBase"]]).all() else np.zeros(3)
        if self.root.performer_hip_height is None and self.root.settings.scale is None:
            return np.zeros(3) if self.root._last is None else self.root._last
        return self.root.locations(p[None], st[None], None if quats is None else quats[None])[0]

    # ------------------------------------------------------------ offline
    def run(self, times: np.ndarray, positions: np.ndarray, states: np.ndarray | None = None, *,
            origin: np.ndarray | None = None, face_yaw: np.ndarray | None = None) -> TakeResult:
        """A whole take: ``times (F,)``, ``positions (F, 25, 3)`` (the take's space), ``states (F, 25)``.

        Filters run frame by frame (they are causal); retargeting and root
        motion run batched over all frames. ``origin (3,)`` world point for
        root displacement (default: this performer's first pelvis). ``face_yaw (F,)`` degrees in the
        sensor's frame (``Take.face_yaws``; NaN where none, None: no face at all).
        Frames where the body is absent (NaN) hold the last pose.
        """
        return drain(self.run_steps(times, positions, states, origin=origin, face_yaw=face_yaw))

    def run_steps(self, times: np.ndarray, positions: np.ndarray, states: np.ndarray | None = None, *,
                  origin: np.ndarray | None = None, chunk: int = 64, face_yaw: np.ndarray | None = None):
        """``run`` as a step generator (``core.steps``): yields ``(frames done, frames)`` after each
        ``chunk`` frames of the frame-by-frame filters; the batched part is the last piece."""
        self.reset()
        t = np.asarray(times, dtype=np.float64)
        world, wst = self.to_world(positions, states)
        F = len(t)
        if world.shape != (F, NUM_JOINTS, 3):
            raise ConfigError(f"pipeline.run: times {t.shape} and positions {world.shape} disagree")
        filt = np.empty_like(world)
        fst = np.empty_like(wst)
        yaw = np.zeros(F)
        corr = np.zeros(F)
        chest = np.full(F, np.nan)
        head = np.zeros(F)
        face = None if face_yaw is None else self.face_world(np.asarray(face_yaw, dtype=np.float64))
        if face is not None and np.shape(face) != (F,):
            raise ConfigError(f"pipeline.run: face_yaw {np.shape(face)} and times {t.shape} disagree")
        gated, gst = self.gate.update_take(t, world, wst)  # the gate reads nothing the filters do
        relabels = None if self.turning is None else self.turning.relabel_take(t, gated, gst)
        for i in range(F):
            filt[i], fst[i], yaw[i], corr[i] = self._filter_one(t[i], gated[i], gst[i], None if face is None else face[i],
                                                                None if relabels is None else next(relabels))
            if self.chest_yaw_deg is not None:
                chest[i] = self.chest_yaw_deg
            head[i] = self.head_twist_deg
            if (i + 1) % chunk == 0 and i + 1 < F:
                yield i + 1, F
        twist = self._head_twist(head)
        res = retarget_frames(self.rig, filt[None], fst[None], yaw_correction=np.radians(corr)[None],
                              missing=self.settings.missing, min_state=self.settings.min_state,
                              head_twist=None if twist is None else twist[None])
        loc = None
        if self.root is not None:
            self.root.calibrate(filt, fst, origin=origin)
            loc = self.root.locations(filt, fst, res.local[0])
        return TakeResult(t, res.local[0], loc, yaw, world, wst, res.valid[0], corr, filt, fst, chest, head)


def process_many(pipelines: Sequence[PerformerPipeline], t: float, positions: np.ndarray,
                 states: np.ndarray | None = None, face_yaw: Sequence[float | None] | None = None
                 ) -> list[FrameResult]:
    """One frame for several performers ``positions (P, 25, 3)``, ``states (P, 25)``, ``face_yaw`` (P,)
    degrees in the sensor's frame or None per performer (None: none at all).

    Pipelines that share a rig are retargeted in one batched call (the
    benchmark's multi-performer path); each keeps its own filter state.
    """
    positions = np.asarray(positions, dtype=np.float64)
    if len(pipelines) != len(positions):
        raise ConfigError(f"process_many: {len(pipelines)} pipelines for {len(positions)} bodies")
    prepared = []
    for k, pl in enumerate(pipelines):
        world, wst, rejected = pl._world_or_absent(positions[k], None if states is None else states[k])
        g, gst, reason = pl.gate_frame(float(t), world, wst)
        face = None if face_yaw is None or face_yaw[k] is None else pl.face_world(face_yaw[k])
        p, st, yaw, corr = pl._filter_one(float(t), g, gst, face)
        prepared.append((world, wst, p, st, yaw, corr, rejected or reason, pl.chest_yaw_deg, pl.head_twist_deg))
    results: list[FrameResult | None] = [None] * len(pipelines)
    groups: dict[int, list[int]] = {}
    for k, pl in enumerate(pipelines):
        groups.setdefault(id(pl.rig), []).append(k)
    for members in groups.values():
        rig = pipelines[members[0]].rig
        joints = np.stack([prepared[k][2] for k in members])[:, None]
        sts = np.stack([prepared[k][3] for k in members])[:, None]
        corr = np.radians([[prepared[k][5]] for k in members])
        lasts = [pipelines[k]._last_basis for k in members]
        initial = None if any(x is None for x in lasts) else np.concatenate(lasts)
        first = pipelines[members[0]].settings
        twist = PerformerPipeline._head_twist([[prepared[k][8]] for k in members])
        res = retarget_frames(rig, joints, sts, yaw_correction=corr, missing=first.missing,
                              min_state=first.min_state, initial=initial, head_twist=twist)
        for row, k in enumerate(members):
            pl = pipelines[k]
            pl._last_basis = res.local[row:row + 1, 0][:, rig.mapped]
            world, wst, p, st, yaw, corr_k, rejected, chest, head = prepared[k]
            loc = pl._root_live(p, st, res.local[row, 0]) if pl.root is not None else None
            results[k] = FrameResult(res.local[row, 0], loc, yaw, world, wst, p, st, corr_k, rejected, chest, head)
    return results  # type: ignore[return-value]




__all__ = ["PipelineSettings", "PerformerPipeline", "FrameResult", "TakeResult", "process_many",
           "hip_line_yaw_deg", "region_drives"]
