"""``eval all`` section ``root_bounds``: root motion and feet on real rigs, every take, IK on and off.

For every rig (the generated test rigs, their round trips through Blender's FBX and glTF exporters and
importers, and the real ``YBot.fbx`` by FBX import and every importer variant of
``test_blend/variants.py`` when ``../shared`` is present) and every take (``ROOT_TAKES``: the committed
takes and every take in ``../shared/data`` that bakes), the take is baked as ``bake`` does
(``blender.takes.headless.bake_results``) with IK on and with IK off, and every frame is scored against the
bounds of ``core.rootbounds``. One row per rig × take: the worst value of each bound, for IK off | on.

The take list is a registry: ``TAKE_SOURCES`` holds functions ``(context) -> [(label, path)]``; append
one to add takes and they get rows like every other take. The fault-injected simulator takes
(``cli/eval_faults.py``) are one such source: a take with a truth beside it (``truth_take_path``) also
gets its Hips error against the truth baked the same way, so the simulator rows are rows of the same table.
"""

from __future__ import annotations

import hashlib
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.retarget import forward_kinematics
from ..core.rootbounds import RigFrame, RootCheck, check_root
from ..core.skeleton import J
from ..evaluation.root_faults import hips_error, normalised, passes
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
SIM_PREFIX = "sim/"
"""Labels of the fault-injected simulator takes (``cli/eval_faults.py``): they run on ``SIM_RIGS`` only."""
SIM_RIGS = ("mixamo", "YBot fbx")
BULK_TAKES = {"shared/msr_action3d/": ("YBot fbx",)}
"""Folders of many short takes (MSR Action3D: 287 clips of Kinect v1) that run on these rigs only: on every
rig they would make the section hours long, and the importer variants are checked on the other takes."""
TRUTH_SUFFIX = ".truth.krec"


def truth_take_path(take_path: Path) -> Path:
    """Where a simulated take's truth, as a take of its own (every joint tracked), sits beside it."""
    take_path = Path(take_path)
    return take_path.with_name(take_path.stem + TRUTH_SUFFIX)


def runs_on(rig_label: str, take_label: str, long_takes: set[str]) -> bool:
    """Whether the table has a row for this rig × take (long and simulated takes run on a few rigs)."""
    if take_label.startswith(SIM_PREFIX):
        return rig_label in SIM_RIGS
    for prefix, rigs in BULK_TAKES.items():
        if take_label.startswith(prefix):
            return rig_label in rigs
    return take_label not in long_takes or rig_label in LONG_TAKE_RIGS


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


def root_rigs(ctx: EvalContext, work: Path, only: tuple[str, ...] | None = None) -> list[tuple[str, Path]]:
    """``(label, .blend)`` of every rig of the table (``only``: these labels), built into ``work`` (reused
    when already there)."""
    import bpy

    make_fixture = from_checkout("test_blend.make_fixtures").make_fixture
    variants = from_checkout("test_blend.variants")
    VARIANTS, build_variant = variants.VARIANTS, variants.build_variant

    work.mkdir(parents=True, exist_ok=True)
    rigs = []
    wanted = (lambda label: True) if only is None else (lambda label: label in only)
    for name in HUMANOID_FIXTURES:
        if not wanted(name):
            continue
        path = work / f"fixture_{name}.blend"
        if not path.is_file():
            bpy.ops.wm.read_factory_settings(use_empty=True)
            make_fixture(name)
            bpy.ops.wm.save_as_mainfile(filepath=str(path.resolve()), check_existing=False)
        rigs.append((name, path))
    for variant in FIXTURE_ROUND_TRIPS:
        if wanted(f"mixamo → {variant}"):
            rigs.append((f"mixamo → {variant}", build_variant(variant, work, source="mixamo")))
    ybot = ctx.samples.parent.parent / "shared" / "data" / "mixamo" / "YBot.fbx"
    if ybot.is_file():
        for variant in VARIANTS:
            if wanted(f"YBot {variant}"):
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


@dataclass
class CheckedBake:
    """A take baked as ``bake`` bakes it, every performer scored by ``core.rootbounds.check_root``:
    ``frame`` the rig's ``RigFrame``; per performer ``checks``, ``hips (F, 3)`` world Hips heads (NaN where
    absent) and ``sigmas``; ``notes`` the bake's one-line measurement and plausibility notes."""

    frame: RigFrame
    checks: list[RootCheck]
    hips: list[np.ndarray]
    sigmas: list[float]
    notes: list[str]


def check_bake(rig_path: Path, take_path: Path, *, use_ik: bool) -> CheckedBake | None:
    """Bake ``take_path`` onto ``rig_path`` (IK on or off) and check every frame (None: no root bone)."""
    from ..blender.takes.headless import bake_results

    baked = bake_results(take_path, rig_path, use_ik=use_ik, report=lambda _msg: None)
    if baked.root_name is None:
        return None
    feet = tuple(baked.rig.bone_map.get(b, b) for b in baked.preset.foot_bones.values())
    frame = RigFrame.from_rest(baked.rig.rest, baked.root_name, feet)
    checks, hips = [], []
    sigmas = [s or 1.0 for s in baked.sigmas]
    for heads, res, sigma in zip(baked_heads(baked), baked.results, sigmas):
        pelvis = np.where((res.input_states[:, J["SpineBase"]] > 0)[:, None], res.input_joints[:, J["SpineBase"]],
                          np.nan)
        checks.append(check_root(frame, heads, pelvis, sigma))
        hips.append(heads[:, frame.root])
    return CheckedBake(frame, checks, hips, sigmas, list(baked.messages))


def truth_error(checked: CheckedBake, truth: CheckedBake) -> dict:
    """The first performer's Hips against the truth's bake: median / p95 (m) after σ (re-scaled about the
    rest Hips from the bake's σ to the truth's: root motion puts a standing performer there whatever σ),
    and ``raw_*`` without that; σ and the truth's σ."""
    anchor = checked.frame.origin + np.array([0.0, 0.0, checked.frame.hip_height])
    after = normalised(checked.hips[0], checked.sigmas[0], truth.sigmas[0], anchor)
    raw = hips_error(checked.hips[0], truth.hips[0])
    return {**hips_error(after, truth.hips[0]), "raw_median_m": raw["median_m"], "raw_p95_m": raw["p95_m"],
            "sigma": checked.sigmas[0], "sigma_true": truth.sigmas[0]}


def score_bake(rig_path: Path, take_path: Path, *, use_ik: bool) -> dict:
    """Bake ``take_path`` onto ``rig_path`` (IK on or off) and score every performer: the worst of each bound
    over the performers, the root's min/max height (m above the rig's floor) and the check's frames; for a
    take with a truth beside it (``truth_take_path``), also the Hips error against the truth's bake
    (``truth_error``) and ``ok`` (``evaluation.root_faults.passes``)."""
    checked = check_bake(rig_path, take_path, use_ik=use_ik)
    if checked is None:
        return {"skipped": "no root bone"}
    checks, lows, highs = checked.checks, [], []  # Hips heights in world metres, as a user reads them
    for hips in checked.hips:
        z = hips[:, 2]
        if np.isfinite(z).any():
            lows.append(float(np.nanmin(z)))
            highs.append(float(np.nanmax(z)))
    worst = {
        "low": min(c.low for c in checks), "low_allowed": min(c.low_allowed for c in checks),
        "high": max(c.high for c in checks), "step": max(c.step for c in checks),
        "step_input": max(c.step_input for c in checks), "sink": max(c.sink for c in checks),
        "frames": sum(c.frames for c in checks), "bad_frames": sum(c.bad_frames for c in checks),
        "hips_min_m": min(lows) if lows else None, "hips_max_m": max(highs) if highs else None,
        "hip_height_m": checked.frame.hip_height, "performers": len(checks), "notes": checked.notes,
    }
    truth = truth_take_path(take_path)
    if truth.is_file():
        reference = check_bake(rig_path, truth, use_ik=use_ik)
        worst.update(truth_error(checked, reference))
        worst["ok"] = passes(worst)
    return worst


def _cell(r: dict) -> str:
    if "skipped" in r:
        return "—"
    flag = "" if r["bad_frames"] == 0 else f" **{r['bad_frames']} bad**"
    return (f"{r['low']:.2f}–{r['high']:.2f} · {r['step']:.2f} m · {r['sink'] * 100:.1f} cm{flag}")


def _error(r: dict) -> str:
    if "median_m" not in r:
        return "—"
    flag = "" if r.get("ok") else " **fails**"
    return f"{100 * r['median_m']:.1f} / {100 * r['p95_m']:.1f} ({r['sigma'] / r['sigma_true']:.3f}){flag}"


def root_table(rows: list[dict]) -> str:
    """The one table: a row per rig × take, the worst value of each bound with IK off and on, and for the
    simulated takes the Hips error against the truth."""
    lines = ["| rig | take | Hips m (IK off) | Hips m (IK on) | IK off: low–high ÷ hip h · step · sink "
             "| IK on: low–high ÷ hip h · step · sink | Hips error cm, median / p95 after σ (σ ÷ true σ): "
             "IK off | IK on |", "|---|---|---|---|---|---|---|---|"]
    for row in rows:
        off, on = row["ik_off"], row["ik_on"]

        def metres(r):
            if "skipped" in r or r.get("hips_min_m") is None:
                return "—"
            return f"{r['hips_min_m']:.2f}–{r['hips_max_m']:.2f}"

        lines.append(f"| {row['rig']} | {row['take']} | {metres(off)} | {metres(on)} | {_cell(off)} | {_cell(on)} "
                     f"| {_error(off)} | {_error(on)} |")
    bakes = [row[k] for row in rows for k in ("ik_off", "ik_on")]
    bad = sum(1 for r in bakes if r.get("bad_frames"))
    skipped = sum(1 for r in bakes if "skipped" in r)
    scored = [r for r in bakes if "median_m" in r]
    lines.append(f"\n{len(rows)} rig × take rows; {bad} of {len(bakes)} bakes break a bound "
                 "(low ≥ full crouch 0.30 or the input pelvis × σ, high ≤ 1.70, step ≤ 0.50 m unless the "
                 f"input moved as far × σ, sink ≤ 2 cm); {skipped} did not bake"
                 + (f"; {sum(1 for r in scored if not r['ok'])} of {len(scored)} simulated bakes miss the "
                    "truth (median ≤ 5 cm, p95 ≤ 15 cm after σ, no frame out)" if scored else ""))
    return "\n".join(lines)


def bounds_rows(rigs: list[tuple[str, Path]], takes: list[tuple[str, Path]]) -> list[dict]:
    """``score_bake`` with IK off and on for every rig × take the table has (``runs_on``), printed as it goes."""
    long_takes = {label for label, path in takes
                  if not label.startswith(SIM_PREFIX) and len(read_take(path).frames) > LONG_TAKE_FRAMES}
    rows = []
    for rig_label, rig_path in rigs:
        for take_label, take_path in takes:
            if not runs_on(rig_label, take_label, long_takes):
                continue
            row = {"rig": rig_label, "take": take_label}
            for key, ik in (("ik_off", False), ("ik_on", True)):
                try:
                    row[key] = score_bake(rig_path, take_path, use_ik=ik)
                except Exception as e:  # a take that does not bake on this rig is a row saying so
                    row[key] = {"skipped": f"{type(e).__name__}: {e}"}
            rows.append(row)
            print(f"root_bounds: {rig_label} × {take_label}: IK off {_cell(row['ik_off'])} {_error(row['ik_off'])}"
                  f" | IK on {_cell(row['ik_on'])} {_error(row['ik_on'])}", flush=True)
    return rows


def work_dir(ctx: EvalContext, name: str) -> Path:
    """``out/eval/<name>`` (kept between runs: the rigs are reused), or a fresh temporary folder."""
    if ctx.out is not None:
        path = ctx.out / name
        path.mkdir(parents=True, exist_ok=True)
        return path
    return Path(tempfile.mkdtemp(prefix=f"kr_{name}_"))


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
    rigs = root_rigs(ctx, work_dir(ctx, "root_rigs"))
    rows = bounds_rows(rigs, root_takes(ctx))
    return SectionResult(root_table(rows), {"rows": rows})


__all__ = ["TAKE_SOURCES", "root_takes", "root_rigs", "score_bake", "check_bake", "CheckedBake", "truth_error",
           "truth_take_path", "baked_heads", "root_table", "bounds_rows"]
