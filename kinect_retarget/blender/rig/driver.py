"""One armature driven by the pipeline: bind its preset, run frames or whole takes, write poses, set IK up.

``capture.session`` (live) and ``takes.bake`` (a take after capture) use only
this module to drive a rig, so both paths bind, filter and write the same way.
Nothing in this module holds state of its own besides the ``Driver`` objects.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import bpy
import numpy as np

from ...core.ik import CHAINS, IKSettings
from ...core.limits import clamp_rotations
from ...core.pipeline import PerformerPipeline, PipelineSettings, process_many
from ...core.retarget import bind_preset
from ...core.rootmotion import RootMotionSettings, root_rig_for
from ...core.skeleton import TakeHeader
from ...core.steps import drain
from ...core.turning import TurningSettings
from ...errors import ConfigError, RigError
from . import ik, rigify
from .pose import reset_to_rest, writer_for
from .rest import rest_data


# ---------------------------------------------------------------- pipeline and poses


class Driver:
    """One armature's retargeting: rest data, the resolved preset, the pipeline and the pose writer.

    ``bone_names (B,)`` every bone of the rig in hierarchy order (the pipeline's
    quaternion order), ``mapped_names`` the bones the preset drives,
    ``root_bone`` the bone taking root motion (None with root motion off),
    ``unit_scale`` metres per armature unit. A Rigify rig gets its capture
    set-up when bound (``blender.rigify``; ``setup_note`` says what was
    switched) and, like any rig whose mapped bones hang off constraint-driven
    bones, a writer that corrects from the evaluated rig
    (``pose.EvaluatedCorrection``); its followers are in ``mapped_names``.
    """

    def __init__(self, obj, config, header: TakeHeader, camera):
        self.object_name = obj.name
        self.setup_changes = rigify.apply_capture_setup(obj)  # Rigify: limbs to FK, neck/head follow
        self.setup_note = rigify.setup_summary(self.setup_changes)
        self.rest = rest_data(obj)
        self.rig, _match = bind_preset(self.rest, config.preset)
        self.preset_name = self.rig.preset.name
        self.pipeline = PerformerPipeline(self.rig, pipeline_settings(config, header),
                                          camera=replace(camera, mirror=bool(config.mirror)))
        self.bone_names = list(self.rig.bone_names)
        self.mapped_names = list(self.rig.driven_names)
        root = root_rig_for(self.rig) if config.use_root else None
        self.root_bone = None if root is None else self.rest.bone_names[root.index]
        self.unit_scale = self.rest.unit_scale()
        self.writer = writer_for(obj, self.rig, root_bone=self.root_bone)
        if self.writer.correction is not None:  # bones turned to follow their mapped bone are keyed too
            self.mapped_names += [n for n in self.writer.correction.followers if n not in self.mapped_names]


def pipeline_settings(config, header: TakeHeader):
    """``core.pipeline.PipelineSettings`` for one performer slot (``config.SlotConfig``) and source."""
    calib = config.calibration or {}
    base = TurningSettings()
    d_max, d_min = base.shoulder_thresholds
    d_max = calib.get("turn_high") or calib.get("shoulder_width") or d_max
    d_min = calib.get("turn_low") or d_min
    hip_max, hip_min = base.hip_thresholds
    widths = (calib.get("shoulder_width") or 0.0, calib.get("hip_width") or 0.0)
    turning = TurningSettings(shoulder_thresholds=(d_max, min(d_min, d_max * 0.95)),
                              hip_thresholds=(calib.get("hip_width") or hip_max, hip_min),
                              frontal_widths=widths if min(widths) > 0.0 else None)
    smoothing, params = "none", {}
    if config.use_smoothing and config.smoothing != "none":
        smoothing = config.smoothing
        if smoothing == "holt":
            strength = float(config.smoothing_strength)
            params = {"preset": "sample_v2" if strength < 0.34 else "default" if strength < 0.67 else "smooth"}
    hip = calib.get("performer_hip_height")
    root = RootMotionSettings(scale=config.root_scale if config.root_scale > 0 else None,
                              lock_x=config.lock_horizontal, lock_y=config.lock_horizontal,
                              hip_height=hip if hip and hip > 0.2 else None)
    return PipelineSettings(use_filter=config.use_turning, turning=turning, smoothing=smoothing,
                            torso_drive=config.torso_drive, face_drive=bool(getattr(config, "face_drive", True)),
                            smoothing_params=params, use_root=config.use_root, root=root,
                            swaps_when_back_facing=header.swaps)


def make_driver(obj, config, header: TakeHeader, camera) -> Driver:
    return Driver(obj, config, header, camera)


def run_drivers(drivers: Sequence[Driver], times: np.ndarray, positions: np.ndarray, states: np.ndarray,
                face_yaws: Sequence[float | None] | None = None) -> list:
    """One live step for several performers: ``positions (P, 25, 3)`` canonical camera space at ``times (P,)``,
    ``face_yaws (P,)`` each body's ``Body.face_yaw`` (None: none).

    Performers whose newest frame is the same are batched in one ``process_many`` call.
    """
    results: list = [None] * len(drivers)
    for t in np.unique(times):
        members = np.flatnonzero(times == t)
        out = process_many([drivers[k].pipeline for k in members], float(t), positions[members], states[members],
                           None if face_yaws is None else [face_yaws[k] for k in members])
        for k, r in zip(members, out):
            results[k] = r
    return results


def run_take(driver: Driver, times: np.ndarray, positions: np.ndarray, states: np.ndarray, *,
             face_yaw: np.ndarray | None = None):
    """A whole take for one performer: ``(quats (N, B, 4), root (N, 3) armature units or None)``;
    ``face_yaw (N,)`` degrees or None as ``PerformerPipeline.run`` takes it."""
    return drain(run_take_steps(driver, times, positions, states, face_yaw=face_yaw))


def run_take_steps(driver: Driver, times: np.ndarray, positions: np.ndarray, states: np.ndarray,
                   chunk: int = ik.BATCH_FRAMES, *, face_yaw: np.ndarray | None = None):
    """``run_take`` as a step generator (``core.steps``): the pipeline's filters, then, for a rig whose
    constraints need it, the evaluated writes, ``chunk`` frames a piece."""
    result = yield from driver.pipeline.run_steps(times, positions, states, chunk=chunk, face_yaw=face_yaw)
    root = result.root_location if driver.root_bone is not None else None
    quats = np.asarray(result.quats)
    if driver.writer.correction is not None:
        quats = yield from evaluated_take_steps(driver.writer, quats, None if root is None else np.asarray(root),
                                                chunk)
    return quats, None if root is None else np.asarray(root)


def evaluated_take(writer, quats: np.ndarray, root: np.ndarray | None, progress=None) -> np.ndarray:
    """Locals ``(N, B, 4)`` that, played back with the rig's constraints, give the pose ``quats (N, B, 4)``
    means: each frame is written through ``writer``'s ``EvaluatedCorrection`` and what it wrote is kept."""
    return drain(evaluated_take_steps(writer, quats, root, 1), progress)


def evaluated_take_steps(writer, quats: np.ndarray, root: np.ndarray | None, chunk: int = ik.BATCH_FRAMES):
    """``evaluated_take`` as a generator: yields ``(frames done, frames)`` after every ``chunk`` frames."""
    out = np.empty_like(np.asarray(quats, dtype=np.float64))
    writer.last_quats = None
    for f in range(len(quats)):
        writer.write(quats[f], None if root is None else root[f])
        out[f] = writer.last_quats
        if (f + 1) % chunk == 0 or f + 1 == len(quats):
            yield f + 1, len(quats)
    return out


def write_pose(obj, driver: Driver, result) -> None:
    """Write one ``core.pipeline.FrameResult`` onto ``obj``'s pose bones, in bulk."""
    root = result.root_location if driver.root_bone is not None else None
    write_pose_arrays(obj, driver, result.quats, root)


def write_pose_arrays(obj, driver: Driver, quats: np.ndarray, root_location: np.ndarray | None) -> None:
    """``quats (B, 4)`` in ``driver.bone_names`` order; ``root_location (3,)`` armature units onto the root bone."""
    if driver.writer.obj.name != obj.name:
        raise RigError(f"pose for {driver.object_name!r} cannot be written onto {obj.name!r}")
    driver.writer.write(quats, root_location)


class LiveIK:
    """A slot's IK during live capture (``rig.ik.IKRig``): set up once, targets moved each tick.

    The set-up stays on the rig after capture (the user removes it with Remove IK Set-up).
    """

    def __init__(self, obj, driver: Driver, config):
        def chain_on(name: str) -> bool:
            return config.ik_spine if name == "spine" else config.ik_arms if name.startswith("arm") else config.ik_legs

        settings = IKSettings(enabled={c: chain_on(c) for c in CHAINS},
                              influence={c: float(config.ik_influence) for c in CHAINS},
                              reach_from_calibration=bool(getattr(config, "ik_calibrated_reach", False)))
        self.rig = ik.IKRig(obj, driver.rig, settings, calibration=config.calibration)
        self.driver = driver
        self.chains = self.rig.setup()

    def update(self, t: float, result, hands=None) -> None:
        """Place the targets for one ``core.pipeline.FrameResult``: the relabelled, smoothed body turned into
        character space; planted feet may move the root up or down (written again when they do)."""
        quats = clamp_rotations(np.asarray(result.quats)[None], self.rig.rest.bone_names, self.rig.limits)[0]
        bases = self.rig.character_bases(quats, result.root_location)
        joints = result.joints if result.filtered_joints is None else result.filtered_joints
        states = result.states if result.filtered_states is None else result.filtered_states
        targets = self.rig.compute(t, joints, states, float(result.yaw_correction_deg), bases, hands=hands)
        # The FK pose within the range-of-motion table, root moved where planted feet want it.
        root = self.rig.lifted_root(result.root_location)
        self.driver.writer.write(self.rig.solve_limbs(quats, root, targets), root)
        self.rig.apply(targets, bases)


IK_UNSUPPORTED = ("IK is not supported yet on this rig: its controls hang off constraint-driven bones "
                  "(a generated Rigify rig), so the pose is written FK only")


def ik_unsupported(driver: Driver) -> str | None:
    """Why the add-on's IK cannot run on ``driver``'s rig, or None when it can.

    ``blender.ik`` converts the constrained pose back to keys through the rest chain,
    which a rig needing ``pose.EvaluatedCorrection`` does not follow (the keys would
    play back wrong), so such rigs are driven and baked FK only until IK learns it.
    """
    return IK_UNSUPPORTED if getattr(driver.writer, "correction", None) is not None else None


def make_live_ik(obj, driver: Driver, config) -> LiveIK | None:
    """``LiveIK`` for a slot with IK on; None when the rig cannot take IK (``ik_unsupported``: then
    ``driver.setup_note`` says so, and the session shows it)."""
    reason = ik_unsupported(driver)
    if reason is not None:
        driver.setup_note = f"{driver.setup_note}; {reason}" if driver.setup_note else reason
        return None
    return LiveIK(obj, driver, config)


def _refuse_ik_bake(obj, driver: Driver, what: str) -> None:
    reason = ik_unsupported(driver)
    if reason is not None:
        raise ConfigError(f"{obj.name}: cannot bake {what}: {reason}. Bake it in FK mode instead "
                          "(the FK bake plays back with the rig's own constraints)")


def remove_ik(objects) -> int:
    """Remove the add-on's IK set-up (and the Rigify capture switches) from ``objects``; returns how many had IK."""
    objects = list(objects)
    for obj in objects:  # the Rigify capture switches go back with the rest of the add-on's set-up
        rigify.remove_capture_setup(obj)
    return sum(1 for obj in objects if ik.remove_ik(obj))


def run_take_visual(obj, driver: Driver, config, times: np.ndarray, positions: np.ndarray, states: np.ndarray,
                    progress=None):
    """A whole take through the IK constraints, returned as plain FK: ``(quats (N, B, 4), root (N, 3) or None)``.

    Sets IK up on ``obj`` for the bake and removes it afterwards — also a set-up
    left by live capture: the baked keys already hold the IK result, and
    constraints left on the rig would apply it a second time on top of them.
    """
    return drain(run_take_visual_steps(obj, driver, config, times, positions, states),
                    None if progress is None else (lambda done, total: progress(done - 1, total)))


def run_take_visual_steps(obj, driver: Driver, config, times: np.ndarray, positions: np.ndarray,
                          states: np.ndarray, chunk: int = ik.BATCH_FRAMES, *, face_yaw: np.ndarray | None = None):
    """``run_take_visual`` as a generator: yields ``(frames done, frames)`` after each depsgraph update
    of at most ``chunk`` frames (the IK is removed also when the generator is closed early)."""
    _refuse_ik_bake(obj, driver, "the IK result (visual bake)")
    result = yield from driver.pipeline.run_steps(times, positions, states, chunk=chunk, face_yaw=face_yaw)
    live = LiveIK(obj, driver, config)
    try:
        quats, roots, _contacts = yield from ik.run_take_steps(live.rig, driver.writer, result, batch=chunk)
    finally:
        ik.remove_ik(obj)
    if driver.root_bone is None:
        roots = None
    return np.asarray(quats), None if roots is None else np.asarray(roots)


def run_take_targets(obj, driver: Driver, config, times: np.ndarray, positions: np.ndarray, states: np.ndarray, *,
                     face_yaw: np.ndarray | None = None):
    """FK plus the IK targets for keeping IK live on the baked rig.

    Sets IK up on ``obj`` (it stays). Returns ``(quats (N, B, 4), root (N, 3)
    or None, tracks)`` where ``tracks`` maps each target/pole empty's name to its
    world locations ``(N, 3)``; a chain without a target in a frame holds its last one.
    """
    _refuse_ik_bake(obj, driver, "with IK kept live")
    result = driver.pipeline.run(times, positions, states, face_yaw=face_yaw)
    live = LiveIK(obj, driver, config)
    ik_rig = live.rig
    quats = clamp_rotations(np.asarray(result.quats), ik_rig.rest.bone_names, ik_rig.limits)
    bases = ik_rig.character_bases_many(quats, result.root_location)
    corr = result.yaw_correction_deg if result.yaw_correction_deg is not None else np.zeros(len(result.time))
    roots = None if result.root_location is None else np.array(result.root_location, dtype=np.float64, copy=True)
    ik_rig.targets.reset()
    n = len(result.time)
    tracks: dict[str, np.ndarray] = {}
    # Keyed targets drive the chains; the feet's orientation constraints have no keys and are switched
    # off (the feet then follow their shins), the root keeps the height planted feet asked for.
    for pb in obj.pose.bones:
        for con in pb.constraints:
            if con.type == "COPY_ROTATION" and con.name.startswith("KR IK "):
                con.influence = 0.0
    for f in range(n):
        targets = ik_rig.compute(float(result.time[f]), result.filtered_joints[f], result.filtered_states[f],
                                 float(corr[f]), bases[f])
        if roots is not None:
            roots[f] = ik_rig.lifted_root(roots[f])
        for cname in ik_rig.chains:
            tgt = targets.get(cname)
            for kind, value in (("target", None if tgt is None else tgt.target),
                                ("pole", None if tgt is None else tgt.pole)):
                name = f"KR {obj.name} {cname} {kind}"
                if name not in bpy.data.objects:
                    continue
                track = tracks.setdefault(name, np.full((n, 3), np.nan))
                if value is not None:
                    track[f] = value
    for name, track in tracks.items():
        tracks[name] = _hold_gaps(track, np.asarray(bpy.data.objects[name].location))
    root = None if driver.root_bone is None else roots
    return quats, None if root is None else np.asarray(root), tracks


def _hold_gaps(track: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows that are NaN take the last finite row before them (``fallback`` before the first)."""
    out = track.copy()
    last = np.asarray(fallback, dtype=np.float64)
    for f in range(len(out)):
        if np.isfinite(out[f]).all():
            last = out[f]
        else:
            out[f] = last
    return out


__all__ = ["Driver", "pipeline_settings", "make_driver", "run_drivers", "run_take", "run_take_steps", "evaluated_take",
           "evaluated_take_steps", "write_pose",
           "write_pose_arrays", "ik_unsupported", "IK_UNSUPPORTED", "remove_ik", "LiveIK", "make_live_ik",
           "run_take_visual", "run_take_visual_steps", "run_take_targets", "reset_to_rest"]
