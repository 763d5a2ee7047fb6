"""``eval all`` section ``root_bounds``: root motion and feet on real rigs, every take, IK on and off.

For every rig (the generated test rigs, their round trips through Blender's FBX and glTF exporters and
importers, and the real ``YBot.fbx`` by FBX import and every importer variant of
``test_blend/variants.py`` when ``../shared`` is present) and every take (``ROOT_TAKES``: the committed
takes and every take in ``../shared/data`` that bakes), the take is baked as ``bake`` does
(``blender.takes.headless.bake_results``) with IK on and with IK off, and every frame is scored against the
bounds of ``core.rootbounds``. One row per rig × take: the worst value of each bound, for IK off | on.

The take list is a registry: ``TAKE_SOURCES`` holds functions ``(context) -> [(label, path)]``; append
one to add takes (fault-injected simulator takes, say) and they get rows like every other take.
"""

from __future__ import annotations

import hashlib
import tempfile
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.retarget import forward_kinematics
from ..core.rootbounds import RigFrame, check_root
from ..core.skeleton import J
from ..io import read_take
from ..errors import ConfigError
from . import from_checkout
from .eval import EvalContext, SectionResult, register_section

TAKE_SUFFIXES = (".txt", ".csv", ".skeleton", ".bvh", ".krec")
HUMANOID_FIXTURES = ("mixamo", "mixamo_short", "mixamo_tall", "mixamo_long_arms", "mixamo_gltf", "unreal",
                     "generic_humanoid", "rigify")
FIXTURE_ROUND_TRIPS = ("fbx", "gltf")
"""Round trips of the ``mixamo`` fixture in the table (every variant is in the tests)."""
LONG_TAKE_FRAMES = 1000
LONG_TAKE_RIGS = ("mixamo", "YBot fbx", "YBot gltf")
"""Takes longer than ``LONG_TAKE_FRAMES`` (the 120 fps BVH clips, minutes of IK each) run on these rigs only."""


def _readable_takes(folder: Path) -> list[Path]:

    out = []
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.suffix.lower() not in TAKE_SUFFIXES:
            continue
        try:
            take = read_take(path)
        except Exception:  # not a take (a readme, a Vicon file, an unsupported format): it does not bake
            continue
        if take.frames:
            out.append(path)
    return out


def committed_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """Every take under ``samples/``."""
    return [(str(p.relative_to(ctx.samples)), p) for p in _readable_takes(ctx.samples)]


def shared_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """Every take under ``../shared/data`` that reads (MSR Action3D and UI-PRMD files do not: no reader)."""
    shared = ctx.samples.parent.parent / "shared" / "data"
    if not shared.is_dir():
        return []
    return [("shared/" + str(p.relative_to(shared)), p) for p in _readable_takes(shared)]


TAKE_SOURCES: list[Callable[[EvalContext], list[tuple[str, Path]]]] = [committed_takes, shared_takes]
"""Where the section's takes come from, in order; a take whose bytes an earlier one had is skipped."""


def root_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    seen: set[str] = set()
    out = []
    for source in TAKE_SOURCES:
        for label, path in source(ctx):
            digest = hashlib.sha1(Path(path).read_bytes()).hexdigest()
            if digest not in seen:
                seen.add(digest)
                out.append((label, Path(path)))
    return out


def root_rigs(ctx: EvalContext, work: Path) -> list[tuple[str, Path]]:
    """``(label, .blend)`` of every rig of the table, built into ``work`` (reused when already there)."""
    import bpy

    make_fixture = from_checkout("test_blend.make_fixtures").make_fixture
    variants = from_checkout("test_blend.variants")
    VARIANTS, build_variant = variants.VARIANTS, variants.build_variant

    work.mkdir(parents=True, exist_ok=True)
    rigs = []
    for name in HUMANOID_FIXTURES:
        path = work / f"fixture_{name}.blend"
        if not path.is_file():
            bpy.ops.wm.read_factory_settings(use_empty=True)
            make_fixture(name)
            bpy.ops.wm.save_as_mainfile(filepath=str(path.resolve()), check_existing=False)
        rigs.append((name, path))
    for variant in FIXTURE_ROUND_TRIPS:
        rigs.append((f"mixamo → {variant}", build_variant(variant, work, source="mixamo")))
    ybot = ctx.samples.parent.parent / "shared" / "data" / "mixamo" / "YBot.fbx"
    if ybot.is_file():
        for variant in VARIANTS:
            rigs.append((f"YBot {variant}", build_variant(variant, work, source=ybot)))
    return rigs


def baked_heads(baked) -> list[np.ndarray]:
    """World bone heads ``(F, B, 3)`` per performer of a ``bake_results`` result (NaN where absent), as the
    baked keys play back: numpy FK of the keyed rotations and root, or, on a rig whose keys play back
    through its own constraints (a generated Rigify rig), Blender's evaluation frame by frame."""
    import bpy

    from ..blender.rig.pose import PoseWriter, evaluated_heads_tails, reset_to_rest

    rest = baked.rig.rest
    root_index = None if baked.root_name is None else rest.index(baked.root_name)
    constrained = any(len(pb.constraints) for pb in baked.obj.pose.bones)
    out = []
    for res in baked.results:
        present = (res.input_states > 0).any(axis=-1)
        root = res.root_location if baked.root_name else None
        if not constrained:
            pose = forward_kinematics(rest, res.quats, root, root_index)
            heads = pose[..., :3, 3] @ rest.object_matrix[:3, :3].T + rest.object_matrix[:3, 3]
        else:
            writer = PoseWriter(baked.obj, rest.bone_names, driven=baked.keyed, root_bone=baked.root_name)
            heads = np.empty((len(res.quats), len(rest.bone_names), 3))
            for f in range(len(res.quats)):
                writer.write(res.quats[f], None if root is None else root[f])
                bpy.context.view_layer.update()
                h, _, names = evaluated_heads_tails(baked.obj)
                at = {n: i for i, n in enumerate(names)}
                heads[f] = h[[at[n] for n in rest.bone_names]]
            writer.restore_modes()
            reset_to_rest(baked.obj)
        heads[~present] = np.nan
        out.append(heads)
    return out


def score_bake(rig_path: Path, take_path: Path, *, use_ik: bool) -> dict:
    """Bake ``take_path`` onto ``rig_path`` (IK on or off) and score every performer: the worst of each bound
    over the performers, the root's min/max height (m above the rig's floor) and the check's frames."""
    from ..blender.takes.headless import bake_results

    baked = bake_results(take_path, rig_path, use_ik=use_ik, report=lambda _msg: None)
    rest = baked.rig.rest
    if baked.root_name is None:
        return {"skipped": "no root bone"}
    feet = tuple(baked.rig.bone_map.get(b, b) for b in baked.preset.foot_bones.values())
    frame = RigFrame.from_rest(rest, baked.root_name, feet)
    checks, lows, highs = [], [], []  # Hips heights in world metres, as a user reads them
    for heads, res, sigma in zip(baked_heads(baked), baked.results, baked.sigmas):
        pelvis = np.where((res.input_states[:, J["SpineBase"]] > 0)[:, None], res.input_joints[:, J["SpineBase"]],
                          np.nan)
        checks.append(check_root(frame, heads, pelvis, sigma or 1.0))
        z = heads[:, frame.root, 2]
        if np.isfinite(z).any():
            lows.append(float(np.nanmin(z)))
            highs.append(float(np.nanmax(z)))
    worst = {
        "low": min(c.low for c in checks), "low_allowed": min(c.low_allowed for c in checks),
        "high": max(c.high for c in checks), "step": max(c.step for c in checks),
        "step_input": max(c.step_input for c in checks), "sink": max(c.sink for c in checks),
        "frames": sum(c.frames for c in checks), "bad_frames": sum(c.bad_frames for c in checks),
        "hips_min_m": min(lows) if lows else None, "hips_max_m": max(highs) if highs else None,
        "hip_height_m": frame.hip_height, "performers": len(checks),
    }
    return worst


def _cell(r: dict) -> str:
    if "skipped" in r:
        return "—"
    flag = "" if r["bad_frames"] == 0 else f" **{r['bad_frames']} bad**"
    return (f"{r['low']:.2f}–{r['high']:.2f} · {r['step']:.2f} m · {r['sink'] * 100:.1f} cm{flag}")


def root_table(rows: list[dict]) -> str:
    lines = ["| rig | take | Hips m (IK off) | Hips m (IK on) | IK off: low–high ÷ hip h · step · sink "
             "| IK on: low–high ÷ hip h · step · sink |", "|---|---|---|---|---|---|"]
    for row in rows:
        off, on = row["ik_off"], row["ik_on"]

        def metres(r):
            return "—" if "skipped" in r else f"{r['hips_min_m']:.2f}–{r['hips_max_m']:.2f}"

        lines.append(f"| {row['rig']} | {row['take']} | {metres(off)} | {metres(on)} | {_cell(off)} | {_cell(on)} |")
    bad = sum(1 for row in rows for k in ("ik_off", "ik_on") if row[k].get("bad_frames"))
    lines.append(f"\n{len(rows)} rig × take rows; {bad} of {2 * len(rows)} bakes break a bound "
                 "(low ≥ full crouch 0.30 or the input pelvis × σ, high ≤ 1.70, step ≤ 0.50 m unless the "
                 "input moved as far × σ, sink ≤ 2 cm)")
    return "\n".join(lines)


@register_section("root_bounds", "Hips height, steps and feet on real rigs and importer variants, every take, "
                                 "IK on and off")
def section_root_bounds(ctx: EvalContext) -> SectionResult:
    try:
        import bpy  # noqa: F401
    except ImportError:
        return SectionResult("", skipped="needs the bpy module (run with a bpy venv: make eval)")
    try:  # the repository's test rigs: importable when eval runs in the repository root
        from_checkout("test_blend.variants")
    except ConfigError:
        return SectionResult("", skipped="test_blend/ (the fixture rigs) is not importable")
    work = (ctx.out / "root_rigs") if ctx.out is not None else Path(tempfile.mkdtemp(prefix="kr_root_rigs_"))
    rigs = root_rigs(ctx, work)
    takes = root_takes(ctx)

    long_takes = {label for label, path in takes if len(read_take(path).frames) > LONG_TAKE_FRAMES}
    rows = []
    for rig_label, rig_path in rigs:
        for take_label, take_path in takes:
            if take_label in long_takes and rig_label not in LONG_TAKE_RIGS:
                continue
            row = {"rig": rig_label, "take": take_label}
            for key, ik in (("ik_off", False), ("ik_on", True)):
                try:
                    row[key] = score_bake(rig_path, take_path, use_ik=ik)
                except Exception as e:  # a take that does not bake on this rig is a row saying so
                    row[key] = {"skipped": f"{type(e).__name__}: {e}"}
            rows.append(row)
            print(f"root_bounds: {rig_label} × {take_label}: IK off {_cell(row['ik_off'])} | IK on "
                  f"{_cell(row['ik_on'])}", flush=True)
    return SectionResult(root_table(rows), {"rows": rows})


__all__ = ["TAKE_SOURCES", "root_takes", "root_rigs", "score_bake", "baked_heads", "root_table"]
