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

Speed: a row's two bakes share one pipeline run (``score_row``: the pipeline does not depend on IK, so the
IK-off bake is the IK-on bake before its IK); ``cli/eval_rows.py`` runs the rows in persistent Blender
workers and caches them. ``score_bake`` is the plain one-bake path (the tests compare the two).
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
from . import from_checkout
from .eval import EvalContext

TAKE_SUFFIXES = (".txt", ".csv", ".skeleton", ".bvh", ".krec")
HUMANOID_FIXTURES = ("mixamo", "mixamo_short", "mixamo_tall", "mixamo_long_arms", "mixamo_gltf", "unreal",
                     "generic_humanoid", "rigify")
OTHER_FIXTURES = ("rigify_metarig", "deer")
"""The other test rigs with a root bone and feet (a Rigify metarig; a quadruped, its hind feet on the floor).
The butterfly (no feet) and the plant (no root bone) have no standing body to bound."""
FIXTURE_ROUND_TRIPS = ("fbx", "gltf")
"""Round trips of the ``mixamo`` fixture in the table (every variant is in the tests)."""
LONG_TAKE_FRAMES = 1000
LONG_TAKE_RIGS = ("mixamo", "YBot fbx", "YBot gltf")
"""Takes longer than ``LONG_TAKE_FRAMES`` (the 120 fps BVH clips, minutes of IK each) run on these rigs only."""
SIM_PREFIX = "sim/"
"""Labels of the fault-injected simulator takes (``cli/eval_faults.py``): they run on ``SIM_RIGS`` only."""
SIM_RIGS = ("mixamo", "YBot fbx")
BULK_TAKES = {"shared/msr_action3d/": ("YBot fbx",), "shared/ui_prmd/": ("YBot fbx",)}
"""Folders of many short takes (MSR Action3D: 287 clips of Kinect v1; UI-PRMD: ``UIPRMD_EPISODES``) that run
on these rigs only: on every rig they would make the section hours long, and the importer variants are
checked on the other takes."""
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


UNREAD: dict[str, str] = {}
"""Files with a take's suffix under ``samples/`` and ``../shared/data`` that do not read (label → why): the
section lists them under the table (a readme, a Vicon marker file)."""


def _readable_takes(folder: Path, prefix: str = "") -> list[Path]:
    out = []
    for path in sorted(folder.rglob("*")):
        if not path.is_file() or path.suffix.lower() not in TAKE_SUFFIXES:
            continue
        try:
            take = read_take(path)
        except Exception as e:  # noqa: BLE001 - not a take (a readme, a Vicon file): listed, it does not bake
            why = str(e).splitlines()[0].replace(str(path), path.name) if str(e) else type(e).__name__
            UNREAD[prefix + str(path.relative_to(folder))] = why
            continue
        if take.frames:
            out.append(path)
        else:
            UNREAD[prefix + str(path.relative_to(folder))] = "no frames"
    return out


def committed_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """Every take under ``samples/``."""
    return [(str(p.relative_to(ctx.samples)), p) for p in _readable_takes(ctx.samples)]


def _shared(ctx: EvalContext) -> Path:
    return ctx.samples.parent.parent / "shared" / "data"


def shared_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """Every take under ``../shared/data`` that reads (``TAKE_SUFFIXES``; the gzipped UI-PRMD episodes are
    ``uiprmd_takes``)."""
    shared = _shared(ctx)
    if not shared.is_dir():
        return []
    return [("shared/" + str(p.relative_to(shared)), p) for p in _readable_takes(shared, "shared/")]


UIPRMD_EPISODES = ("e01",)
"""The UI-PRMD episodes of ``../shared`` in the table (``uiprmd_takes``): 1800 episodes (9 movements × 10
subjects × 10 repetitions, correct and incorrect) would be 128,000 frames, more than the rest of the table;
the first repetition of every movement, subject and way (180 takes) runs. None: every episode."""


def uiprmd_takes(ctx: EvalContext) -> list[tuple[str, Path]]:
    """The UI-PRMD episodes in ``../shared/data/ui_prmd`` (``UIPRMD_EPISODES``), by their positions file (its
    angles file is the same episode: the reader builds the same take from either)."""
    folder = _shared(ctx) / "ui_prmd"
    if not folder.is_dir():
        return []
    paths = sorted(folder.glob("kinect_pos*/m*_s*_e*_positions*.txt.gz"))
    if UIPRMD_EPISODES is not None:
        paths = [p for p in paths if p.name.split("_")[2] in UIPRMD_EPISODES]
    return [("shared/" + str(p.relative_to(_shared(ctx))), p) for p in paths]


TAKE_SOURCES: list[Callable[[EvalContext], list[tuple[str, Path]]]] = [committed_takes, shared_takes, uiprmd_takes]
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
    for name in HUMANOID_FIXTURES + OTHER_FIXTURES:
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

    return checked_bake(bake_results(take_path, rig_path, use_ik=use_ik, report=lambda _msg: None))


def check_bakes(rig_path: Path, take_path: Path, *, take=None) -> list:
    """``[check_bake(use_ik=False), check_bake(use_ik=True)]`` from one pipeline run (``bake_results``'s
    ``before_ik``); an item is the exception where that bake raised (``take``: ``take_path`` already read)."""
    from ..blender.takes.headless import bake_results

    out: list = []

    def before_ik(baked) -> None:
        try:
            out.append(checked_bake(baked))
        except Exception as e:  # noqa: BLE001 - this bake's failure is its cell; IK on goes ahead
            out.append(e)

    try:
        out.append(checked_bake(bake_results(take_path, rig_path, use_ik=True, report=lambda _msg: None,
                                             take=take, before_ik=before_ik)))
    except Exception as e:  # noqa: BLE001 - both bakes (or IK on only, after the IK-off check) failed
        out += [e] * (2 - len(out))
    return out


def checked_bake(baked) -> CheckedBake | None:
    """A ``bake_results`` result with every frame of every performer checked (None: no root bone)."""
    if baked.root_name is None:
        return None
    feet = tuple(baked.rig.bone_map.get(b, b) for b in baked.preset.foot_bones.values())
    frame = RigFrame.from_rest(baked.rig.rest, baked.root_name, feet)
    checks, hips = [], []
    sigmas = [s or 1.0 for s in baked.sigmas]
    for heads, res, sigma in zip(baked_heads(baked), baked.results, sigmas):
        pelvis = np.where((res.input_states[:, J["SpineBase"]] > 0)[:, None], res.input_joints[:, J["SpineBase"]],
                          np.nan)
        ankles = [J["AnkleLeft"], J["AnkleRight"]]
        ankle_z = np.where(res.input_states[:, ankles] > 0, res.input_joints[:, ankles, 2], np.nan)
        checks.append(check_root(frame, heads, pelvis, sigma, ankle_z))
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
    truth = truth_take_path(take_path)
    return scored(checked, check_bake(rig_path, truth, use_ik=use_ik) if truth.is_file() else None)


def scored(checked: CheckedBake, reference: CheckedBake | None = None) -> dict:
    """``score_bake``'s cell from a checked bake and, for a simulated take, its truth's checked bake."""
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
        "hover": max(c.hover for c in checks), "hover_frames": sum(c.hover_frames for c in checks),
        "hips_min_m": min(lows) if lows else None, "hips_max_m": max(highs) if highs else None,
        "hip_height_m": checked.frame.hip_height, "performers": len(checks), "notes": checked.notes,
    }
    if reference is not None:
        worst.update(truth_error(checked, reference))
        worst["ok"] = passes(worst)
    return worst


def _skipped(e: BaseException) -> dict:
    return {"skipped": f"{type(e).__name__}: {e}"}


def plain(value):
    """``value`` with numpy scalars and arrays as plain Python (JSON as it is cached and sent)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [plain(v) for v in value]
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    return value


def score_row(rig_path: Path, take_path: Path, *, take=None) -> dict:
    """One row of the table: ``{"ik_off": score_bake(use_ik=False), "ik_on": score_bake(use_ik=True)}`` (a
    bake that raised: ``{"skipped": its error}``), from one pipeline run per take (``check_bakes``)."""
    truth = truth_take_path(take_path)
    pair = check_bakes(rig_path, take_path, take=take)
    references = [None, None]
    if truth.is_file() and any(isinstance(c, CheckedBake) for c in pair):
        references = check_bakes(rig_path, truth)
    row = {}
    for key, checked, reference in zip(("ik_off", "ik_on"), pair, references):
        if isinstance(checked, BaseException):
            row[key] = _skipped(checked)
        elif checked is None:
            row[key] = {"skipped": "no root bone"}
        elif isinstance(reference, BaseException):
            row[key] = _skipped(reference)
        else:
            row[key] = scored(checked, reference)
    return plain(row)


def _cell(r: dict) -> str:
    if "skipped" in r:
        return "—"
    flag = "" if r["bad_frames"] == 0 else f" **{r['bad_frames']} bad**"
    floats = f" · floats {r['hover'] * 100:.0f} cm ×{r['hover_frames']}" if r.get("hover_frames") else ""
    return (f"{r['low']:.2f}–{r['high']:.2f} · {r['step']:.2f} m · {r['sink'] * 100:.1f} cm{flag}{floats}")


def _error(r: dict) -> str:
    if "median_m" not in r:
        return "—"
    flag = "" if r.get("ok") else " **fails**"
    return f"{100 * r['median_m']:.1f} / {100 * r['p95_m']:.1f} ({r['sigma'] / r['sigma_true']:.3f}){flag}"


NOT_RUN = "not run (--cached-only: not in the row cache)"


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
    not_run = [row for row in rows if row["ik_off"].get("skipped") == NOT_RUN]
    rows = [row for row in rows if row["ik_off"].get("skipped") != NOT_RUN]
    bakes = [row[k] for row in rows for k in ("ik_off", "ik_on")]
    bad = sum(1 for r in bakes if r.get("bad_frames"))
    skipped = sum(1 for r in bakes if "skipped" in r)
    floating = sum(1 for r in bakes if r.get("hover_frames"))
    scored = [r for r in bakes if "median_m" in r]
    lines.append(f"\n{len(rows)} rig × take rows; {bad} of {len(bakes)} bakes break a bound "
                 "(low ≥ full crouch 0.30 or the input pelvis × σ, high ≤ 1.70, step ≤ 0.50 m unless the "
                 f"input moved as far × σ, sink ≤ 2 cm); {skipped} did not bake; in {floating} the feet float "
                 "(more than 10 cm up while the performer's foot is planted: shown, not a bound)"
                 + (f"; {sum(1 for r in scored if not r['ok'])} of {len(scored)} simulated bakes miss the "
                    "truth (median ≤ 5 cm, p95 ≤ 15 cm after σ, no frame out)" if scored else ""))
    reasons = [f"* {row['rig']} × {row['take']}, IK {'off' if k == 'ik_off' else 'on'}: {row[k]['skipped']}"
               for row in rows for k in ("ik_off", "ik_on") if "skipped" in row[k]]
    if reasons:
        lines += ["", "Did not bake:"] + reasons
    if not_run:
        per_rig: dict[str, list[str]] = {}
        for row in not_run:
            per_rig.setdefault(row["rig"], []).append(row["take"])
        lines += ["", f"Not run (not in the row cache): {len(not_run)} rows: " + "; ".join(
            f"{rig} × {len(t)} takes" + (f" ({', '.join(t)})" if len(t) <= 3 else "") for rig, t in per_rig.items())]
    return "\n".join(lines)


def work_dir(ctx: EvalContext, name: str) -> Path:
    """``out/eval/<name>`` (kept between runs: the rigs are reused), or a fresh temporary folder."""
    if ctx.out is not None:
        path = ctx.out / name
        path.mkdir(parents=True, exist_ok=True)
        return path
    return Path(tempfile.mkdtemp(prefix=f"kr_{name}_"))


__all__ = ["TAKE_SOURCES", "root_takes", "root_rigs", "score_bake", "score_row", "check_bake", "check_bakes",
           "CheckedBake", "truth_error", "truth_take_path", "baked_heads", "root_table", "NOT_RUN"]
