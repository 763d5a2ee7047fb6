"""``eval all --sections chest_yaw``: the chest yaw against truth — the estimator (core.chest_yaw) and the character.

Two tables per source: the estimates themselves (raw shoulder line, turning filter chest, estimator),
and the CHARACTER: the yaw of the line between the world heads of the two upper-arm bones of the
Mixamo preset on YBot's measured rest skeleton (``test_blend/data/ybot_rest.json``, what ``bake --dump``
evaluates in Blender), retargeted through ``core.pipeline`` as ``bake`` does (turning filter, one-euro
smoothing) with ``torso_drive="pelvis"`` (before: the Kinect shoulders give the chest its twist) and
``"chest"`` (the chest-yaw estimate places the shoulders; the spine chain shares the twist). On the
simulator the character's pelvis (the line between the thigh bones' heads) is scored too, and "settle s"
is the worst take's time from its start after which the yaw stays within 45° of the truth.

* KERAAL C-0 CTK/ELK/RTK: the yaw of the Kinect shoulder line (raw), of the turning filter's chest
  and of the estimator against the line between the Vicon LeftShoulder and RightShoulder markers,
  aligned by :func:`kinect_retarget.core.chest_yaw.aligned_error` (lag within ±0.5 s minimising the
  RMS of the mean-removed difference, then the median offset removed). Median / p95 of |error|.
* Simulated turning take (131_03) at the context's cameras and seeds: the same three against the
  simulator's shoulder-line truth with its known offset; median of medians, worst per-take p95, flips.
"""

from __future__ import annotations

import numpy as np

from ..core import coords, simulator
from ..core.chest_yaw import aligned_error, run_chest_yaw
from ..core.coords import line_yaw_deg, wrap_deg
from ..core.pipeline import PerformerPipeline, PipelineSettings
from ..core.quat import matrix_from_quat
from ..core.retarget import forward_kinematics
from ..core.evaluation import format_table, score_yaw
from ..core.skeleton import J
from ..core.turning import SHOULDERS, TurningSettings
from ..io import bvh
from ..io.keraal import read_keraal_kinect, read_keraal_vicon
from . import from_checkout
from .eval import KERAAL_EXERCISES, EvalContext, SectionResult, _sampled, register_section, world_bodies

SIM_CLIP = "bvh/131_03.bvh"
ROWS = ("raw shoulder line", "turning filter chest", "chest-yaw estimator")
SDK_ROW = "Kinect SDK SpineShoulder orientation (not fused)"
CHARACTER_ROWS = {"character, pelvis drive (before)": "pelvis", "character, chest drive": "chest"}
LINES = {"chest": ("LeftArm", "RightArm"), "pelvis": ("LeftUpLeg", "RightUpLeg")}
LIMBS = {"arms": (("LeftArm", "LeftForeArm", "ShoulderLeft", "ElbowLeft"),
                  ("RightArm", "RightForeArm", "ShoulderRight", "ElbowRight"),
                  ("LeftForeArm", "LeftHand", "ElbowLeft", "WristLeft"),
                  ("RightForeArm", "RightHand", "ElbowRight", "WristRight")),
         "legs": (("LeftUpLeg", "LeftLeg", "HipLeft", "KneeLeft"), ("RightUpLeg", "RightLeg", "HipRight", "KneeRight"),
                  ("LeftLeg", "LeftFoot", "KneeLeft", "AnkleLeft"), ("RightLeg", "RightFoot", "KneeRight", "AnkleRight"))}
"""Limb bones (preset names: the bone, the bone whose head ends it) and the truth joints of the same segment."""


def character_yaws(rig, t, p, s, swaps, drive: str, truth_joints=None) -> dict[str, np.ndarray]:
    """The character's shoulder-line and hip-line yaw ``(F,)`` (world, degrees) for one take and torso drive.

    With ``truth_joints (F, 25, 3)`` (the simulator's, at the take's frames) also ``"arms"``/``"legs"``: the
    median angle (degrees, one number) of the character's upper-arm and forearm / thigh and shin directions
    to the true segments, both taken relative to their own hip line's yaw (the body's turn is scored by the
    yaw rows; this is the limbs' direction in the body)."""
    pipe = PerformerPipeline(rig, PipelineSettings(smoothing="one_euro", use_root=False, swaps_when_back_facing=swaps,
                                                   torso_drive=drive))
    res = pipe.run(t, p, s)
    rest = rig.rest
    om = rest.object_matrix
    heads = forward_kinematics(rest, res.quats)[..., :3, 3] @ om[:3, :3].T + om[:3, 3]
    bone = lambda n: rest.bone_names.index(rig.bone_map.get(n, n))  # noqa: E731
    out = {}
    for region, (left, right) in LINES.items():
        out[region] = line_yaw_deg(heads[:, bone(left)], heads[:, bone(right)])
    if truth_joints is not None:
        g = np.asarray(truth_joints, dtype=np.float64)
        turn = np.radians(out["pelvis"] - line_yaw_deg(g[:, J["HipLeft"]], g[:, J["HipRight"]]))
        c, s_ = np.cos(turn), np.sin(turn)
        for group, limbs in LIMBS.items():
            angles = []
            for b0, b1, j0, j1 in limbs:
                d = heads[:, bone(b1)] - heads[:, bone(b0)]
                v = g[:, J[j1]] - g[:, J[j0]]
                v = np.stack([c * v[:, 0] - s_ * v[:, 1], s_ * v[:, 0] + c * v[:, 1], v[:, 2]], axis=-1)
                cos = (d * v).sum(-1) / (np.linalg.norm(d, axis=-1) * np.linalg.norm(v, axis=-1))
                angles.append(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))
            out[group] = float(np.nanmedian(np.concatenate(angles)))
    return out


def sdk_joint_yaw(take, joint: str) -> np.ndarray:
    """``(F,)`` yaw (world, degrees) of the X axis of the Kinect SDK's own orientation of ``joint`` (the first
    body; NaN where the source gives none). Measured beside the estimates, not fused (docs/EVALUATION.md §2a)."""
    t, p, s = take.arrays()
    pose = coords.camera_pose_for(take.header, p, s)
    q = np.array([np.full(4, np.nan) if not f.bodies or f.bodies[0].orientations is None
                  else f.bodies[0].orientations[J[joint]] for f in take.frames])
    x = matrix_from_quat(np.nan_to_num(q, nan=0.0) + np.isnan(q).any(-1, keepdims=True) * [1.0, 0, 0, 0])[:, :, 0]
    x = x @ pose.rotation.T
    out = np.degrees(np.arctan2(x[:, 1], x[:, 0]))
    return np.where(np.isnan(q).any(-1), np.nan, out)


def _estimates(t, p, s, swaps):

    out = run_chest_yaw(t, p, s, TurningSettings(swaps=swaps))
    return dict(zip(ROWS, (line_yaw_deg(p[:, SHOULDERS[0]], p[:, SHOULDERS[1]]), out["filter_chest_yaw_deg"],
                           out["chest_yaw_deg"])))


def _settle_s(t, est, truth, offset) -> float:
    """Seconds from the take's start after which the estimate stays within 45° of the truth (the right
    region; ``inf`` when it ends outside)."""
    err = np.abs(wrap_deg(np.asarray(est) - offset - np.asarray(truth)))
    bad = np.flatnonzero(err >= 45.0)
    if not len(bad):
        return 0.0
    return float(t[bad[-1] + 1] - t[0]) if bad[-1] + 1 < len(t) else float("inf")


def _format(title: str, rows: dict, columns) -> str:
    return format_table(title, rows, columns)


@register_section("chest_yaw", "chest yaw of the estimator and of the character (pelvis and chest torso drive) "
                               "against the Vicon shoulder markers on KERAAL C-0 and the simulator's shoulder line")
def section_chest_yaw(ctx: EvalContext) -> SectionResult:

    lines, data = [], {"keraal": {}, "sim": {}}
    rig = from_checkout("bench.synthetic").default_benchmark_rig()
    folder = ctx.samples / "keraal"
    cols = [("median", "median°", ".1f"), ("p95", "p95°", ".1f"), ("lag_s", "lag s", "+.2f")]
    for e in KERAAL_EXERCISES:
        kin, vic = folder / f"G3-Kinect-{e}-P1T1-Unknown-C-0.txt", folder / f"G3-Vicon-{e}-P1T1-Unknown-C-0.txt"
        if not (kin.is_file() and vic.is_file()):
            continue
        take = read_keraal_kinect(kin)
        t, p, s, swaps = world_bodies(take)
        vicon = read_keraal_vicon(vic)
        truth = vicon.line_yaw_deg("LeftShoulder", "RightShoulder")
        rows = {}
        ests = _estimates(t, p, s, swaps)
        ests[SDK_ROW] = sdk_joint_yaw(take, "SpineShoulder")
        for row, drive in CHARACTER_ROWS.items():
            ests[row] = character_yaws(rig, t, p, s, swaps, drive)["chest"]
        for row, est in ests.items():
            r = aligned_error(t, est, vicon.time, truth)
            rows[row] = {k: r[k] for k in ("median", "p95", "lag_s", "offset_deg")}
        data["keraal"][e] = rows
        lines.append(_format(f"KERAAL {e} C-0: shoulder-line yaw vs Vicon shoulder markers", rows, cols))
    if (ctx.samples / SIM_CLIP).is_file():
        sim_rows = ROWS + tuple(CHARACTER_ROWS) + tuple(f"{r} — pelvis" for r in CHARACTER_ROWS)
        takes = {row: [] for row in sim_rows}
        limbs = {row: [] for row in CHARACTER_ROWS}
        for cam in ctx.camera_yaws:
            for seed in ctx.seeds:
                take, truth = bvh.simulate_bvh(ctx.samples / SIM_CLIP, camera_yaw_deg=cam, seed=seed, noise=ctx.noise)
                t, p, s, swaps = world_bodies(take)
                g = _sampled(truth["time"], truth["chest_yaw_deg"], t)
                g_pelvis = _sampled(truth["time"], truth["yaw_deg"], t)
                off = simulator.truth_yaw_offset(truth)
                ests = {row: (est, g) for row, est in _estimates(t, p, s, swaps).items()}
                at = np.clip(np.searchsorted(truth["time"], t - 1e-9), 0, len(truth["time"]) - 1)
                for row, drive in CHARACTER_ROWS.items():
                    ch = character_yaws(rig, t, p, s, swaps, drive, truth_joints=truth["joints"][at])
                    ests[row] = (ch["chest"], g)
                    ests[f"{row} — pelvis"] = (ch["pelvis"], g_pelvis)
                    limbs[row].append({"camera_yaw_deg": cam, "seed": seed, **{k: ch[k] for k in LIMBS}})
                for row, (est, g) in ests.items():
                    ok = np.isfinite(est) & np.isfinite(g)
                    r = score_yaw(t[ok], est[ok], g[ok], offset_deg=off)
                    takes[row].append({"camera_yaw_deg": cam, "seed": seed, "median": r["median"], "p95": r["p95"],
                                       "flips": r["flips"], "settle_s": _settle_s(t[ok], est[ok], g[ok], r["offset"])})
        pooled = {row: {"median": float(np.median([r["median"] for r in rs])),
                        "p95": float(np.max([r["p95"] for r in rs])), "flips": int(sum(r["flips"] for r in rs)),
                        "settle_s": float(np.max([r["settle_s"] for r in rs]))}
                  for row, rs in takes.items()}
        limb_rows = {row: {k: float(np.median([r[k] for r in rs])) for k in LIMBS} for row, rs in limbs.items()}
        before, after = (limbs[r] for r in CHARACTER_ROWS)
        limb_rows["change, worst take"] = {k: float(max(a[k] - b[k] for a, b in zip(after, before))) for k in LIMBS}
        data["sim"] = {"pooled": pooled, "takes": takes, "limbs": limb_rows, "limb_takes": limbs, "seeds": list(ctx.seeds),
                       "cameras": list(ctx.camera_yaws), "simulator_version": simulator.SIMULATOR_VERSION}
        lines.append(_format(f"{SIM_CLIP}: {len(takes[ROWS[0]])} simulated takes, seeds {ctx.seeds[0]}–{ctx.seeds[-1]}, "
                             f"cameras {', '.join(f'{c:g}' for c in ctx.camera_yaws)} (median of medians, worst "
                             f"per-take p95, total flips)", pooled,
                             [("median", "median°", ".1f"), ("p95", "worst p95°", ".1f"), ("flips", "flips", "d"),
                              ("settle_s", "worst settle s", ".2f")]))
        lines.append(_format("the character's limb directions against the true segments, relative to each one's hip "
                             "line (median of per-take medians, degrees; last row: chest − pelvis drive, worst take)",
                             limb_rows, [(k, f"{k}°", ".2f") for k in LIMBS]))
    if not lines:
        return SectionResult("", skipped=f"neither KERAAL C-0 pairs nor {SIM_CLIP} under {ctx.samples}")
    return SectionResult("\n\n".join(lines), data)
