"""``eval all --sections root_faults``: root motion under tracking faults (needs bpy).

Every fault mode of the simulator (docs/SIMULATOR.md "Fault injection") on the 131_03 hop, the
two real failures reproduced on CMU 13_29 (a squat whose legs are mis-tracked from the first
frame; two people, the performer's legs hidden by the other), and the two clips clean, each baked
with ``bake`` (IK on and off) onto the Mixamo fixture and, when ``../shared`` has it, YBot by FBX
import. One row per rig × take × IK: the Hips error against the truth (the true joints baked the same
way: same rig, same IK setting, present in the same frames; its σ from the true joints) and the
worst value of each bound (``kinect_retarget.evaluation.root_faults``).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

from ..core import presets
from ..core.evaluation import format_table
from ..core.ik import min_reach
from ..core.retarget import bind
from ..core.rootmotion import root_rig_for
from ..core.skeleton import TRACKED, Body, Frame, Take, TakeHeader
from ..evaluation.root_faults import hips_error, normalised, passes, root_bounds
from ..io.bvh import simulate_bvh
from ..io.krec import write_krec
from .eval import EvalContext, SectionResult, register_section

HOP = "bvh/scaled_131_03.bvh"
SQUATS = "bvh/CMU_13_29.bvh"
TAKES = (
    ("hop clean", HOP, ()),
    ("hop legs_mistracked", HOP, ("legs_mistracked",)),
    ("hop legs_occluded", HOP, ("legs_occluded",)),
    ("hop cropped_knees", HOP, ("cropped_knees",)),
    ("hop enter_leave", HOP, ("enter_leave",)),
    ("hop id_swap", HOP, ("id_swap",)),
    ("hop joint_jump", HOP, ("joint_jump",)),
    ("squats clean", SQUATS, ()),
    ("squats legs_mistracked (failure 2)", SQUATS, ("legs_mistracked",)),
    ("squats legs_occluded (failure 3)", SQUATS, ("legs_occluded",)),
)
SEED = 1


def rigs(ctx: EvalContext) -> list[tuple[str, Path]]:
    """The bundled fixture rig and, when ``../shared`` is there, YBot by FBX import (paths from the repository root)."""
    repo = ctx.samples.parent
    out = [("mixamo fixture", repo / "test_blend" / "mixamo.blend")]
    ybot = repo.parent / "shared" / "data" / "mixamo" / "YBot.fbx"
    if ybot.is_file():
        out.append(("YBot.fbx", ybot))
    return out


def character_facts(obj, rig) -> dict:
    """Floor, standing Hips height, full-crouch Hips height and the Hips bone of the rig (world metres)."""
    from ..blender.rig.ik import IKRig

    ik = IKRig(obj, rig)
    root = root_rig_for(rig)
    heads = rig.rest.world_heads()
    legs = [c for c in ik.chains.values() if c.name.startswith("leg")]
    base_z = float(np.mean([heads[rig.rest.bone_names.index(c.bones[0]), 2] for c in legs]))
    fold = min(min_reach((c.upper, c.lower)) for c in legs)
    crouch = ik.floor_z + ik.ankle_height + fold + (root.head_world[2] - base_z)
    return {"floor_z": ik.floor_z, "standing_hip_z": float(root.head_world[2] - ik.floor_z),
            "crouch_z": float(crouch), "root": root}


def truth_take(take, truth: dict):
    """The true joints as a take (Blender world, every joint tracked), present where ``take``'s body "1" is."""
    joints = np.asarray(truth["joints"], dtype=np.float64)
    frames = []
    for i, f in enumerate(take.frames):
        here = any(b.id == "1" for b in f.bodies)
        body = Body(id="1", positions=joints[i].copy(), states=np.full(len(joints[i]), TRACKED, np.int8))
        bodies = [body] if here else []
        frames.append(Frame(t=f.t, seq=i, bodies=bodies))
    h = take.header
    return Take(TakeHeader(joint_set=h.joint_set, fps=h.fps, source=f"truth:{h.source}", space="blender_world",
                           swaps_when_back_facing=False), frames)


def bake_hips(take_path: Path, rig_path: Path, *, use_ik: bool, work: Path) -> dict:
    """Bake a take onto a rig; its first performer's Hips, lowest foot point, input pelvis, σ and notes."""
    import bpy

    from ..blender.rig.rest import rest_data
    from ..blender.takes import headless

    out = work / f"{take_path.stem}_{'ik' if use_ik else 'fk'}.blend"
    dump = out.with_suffix(".npz")
    summary = headless.bake(str(take_path), str(rig_path), out=str(out), use_ik=use_ik, dump=str(dump),
                            report=lambda line: None)
    obj = bpy.data.objects[summary.armatures[0]]
    preset = presets.load_preset(summary.preset)
    rest = rest_data(obj)
    bone_map, _ = presets.resolve(preset, rest.bone_names)
    facts = character_facts(obj, bind(rest, preset, bone_map))
    with np.load(dump, allow_pickle=False) as z:
        names = [str(n) for n in z["bone_names"]]
        heads, tails = z["heads"][0], z["tails"][0]
        pelvis_in = z["input_joints"][0][:, 0]
    feet = [i for i, n in enumerate(names) if "foot" in n.lower() or "toe" in n.lower()]
    pts = np.concatenate([heads[:, feet, 2], tails[:, feet, 2]], axis=1)
    feet_z = np.where(np.isfinite(pts).any(1), np.nanmin(np.where(np.isfinite(pts), pts, np.inf), axis=1), np.nan)
    for p in (out, dump):
        p.unlink(missing_ok=True)
    return {"hips": heads[:, names.index(facts["root"].name)], "feet_z": feet_z, "pelvis_in": pelvis_in,
            "sigma": float(summary.sigmas[0]), "facts": facts,
            "notes": [w for w in summary.warnings if w.startswith("body ")]}


def score(baked: dict, reference: dict) -> dict:
    """One row: the baked Hips against the truth's bake, and the bounds on the baked take."""
    f = baked["facts"]
    root = f["root"]
    anchor = root.head_world
    after = normalised(baked["hips"], baked["sigma"], reference["sigma"], anchor)
    raw = hips_error(baked["hips"], reference["hips"])
    return {**hips_error(after, reference["hips"]), "raw_median_m": raw["median_m"], "raw_p95_m": raw["p95_m"],
            **root_bounds(baked["hips"], baked["feet_z"], baked["pelvis_in"], sigma=baked["sigma"],
                          standing_hip_z=f["standing_hip_z"], crouch_z=f["crouch_z"], floor_z=f["floor_z"]),
            "sigma": baked["sigma"], "sigma_true": reference["sigma"], "notes": baked["notes"]}


def bake_and_score(take, truth: dict, path: Path, rig_path: Path, *, use_ik: bool, work: Path) -> dict:
    """Bake a simulated take and its truth (``truth_take``) the same way; ``score`` the take against it."""
    ref_path = path.with_name(path.stem + "_truth.krec")
    write_krec(ref_path, truth_take(take, truth))
    reference = bake_hips(ref_path, rig_path, use_ik=use_ik, work=work)
    return score(bake_hips(path, rig_path, use_ik=use_ik, work=work), reference)


COLUMNS = [("median_cm", "Hips err median cm", ".1f"), ("p95_cm", "p95 cm", ".1f"),
           ("raw_cm", "same σ: median / p95 cm", ""),
           ("crouch_margin_cm", "min over crouch cm", ".1f"), ("max_hips_ratio", "max Hips / standing", ".2f"),
           ("max_step_cm", "max step cm", ".1f"), ("min_foot_cm", "min foot cm", ".1f"),
           ("frames_out", "frames out", "d"), ("sigma_ratio", "σ / true σ", ".3f"), ("ok", "ok", "")]


def _printable(row: dict) -> dict:
    return {"median_cm": 100 * row["median_m"], "p95_cm": 100 * row["p95_m"],
            "raw_cm": f"{100 * row['raw_median_m']:.1f} / {100 * row['raw_p95_m']:.1f}",
            "crouch_margin_cm": 100 * row["crouch_margin_m"], "max_hips_ratio": row["max_hips_ratio"],
            "max_step_cm": 100 * row["max_step_m"], "min_foot_cm": 100 * row["min_foot_m"],
            "frames_out": row["frames_out"], "sigma_ratio": row["sigma"] / row["sigma_true"],
            "ok": "yes" if passes(row) else "NO"}


@register_section("root_faults", "root motion under tracking faults: Hips error and bounds on fault-injected takes")
def section_root_faults(ctx: EvalContext) -> SectionResult:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return SectionResult("", skipped="needs Blender's bpy module (run with .venv/bpy45/bin/python)")
    if not (ctx.samples / HOP).is_file():
        return SectionResult("", skipped=f"no {ctx.samples / HOP}")
    data: dict = {}
    texts = []
    with tempfile.TemporaryDirectory(prefix="root_faults_") as tmp:
        work = Path(tmp)
        takes = []
        for label, clip, faults in TAKES:
            if not (ctx.samples / clip).is_file():
                continue
            take, truth = simulate_bvh(ctx.samples / clip, seed=SEED, faults=faults)
            path = work / (label.split(" (")[0].replace(" ", "_") + ".krec")
            write_krec(path, take)
            takes.append((label, take, path, truth))
        for rig_label, rig_path in rigs(ctx):
            table = {}
            for label, take, path, truth in takes:
                for use_ik in (False, True):
                    row = bake_and_score(take, truth, path, rig_path, use_ik=use_ik, work=work)
                    key = f"{label}, IK {'on' if use_ik else 'off'}"
                    data[f"{rig_label}: {key}"] = row
                    table[key] = _printable(row)
            texts.append(format_table(f"{rig_label} (seed {SEED}, camera in front at 3 m)", table, COLUMNS))
    return SectionResult("\n\n".join(texts), data)
