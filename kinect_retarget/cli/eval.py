"""``eval``: score the turning filter and the smoothers against ground truth and print tables (docs/EVALUATION.md).

``python -m kinect_retarget eval turning TAKE [--truth TRUTH.npz] [--json OUT]``
scores one take (a simulated take's ``NAME.truth.npz`` is found beside it when
``--truth`` is not given). ``python -m kinect_retarget eval all --out DIR``
runs every registered section (``eval list`` names them), prints each table
and writes ``DIR/<section>.json`` and ``DIR/eval.json``.

Sections are a registry: another module adds one with
``@register_section("name", "what it measures")`` on a function
``(context: EvalContext) -> SectionResult`` and lists its module in
``SECTION_MODULES`` (imported when present), so ``eval all`` picks it up.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Callable

import numpy as np

from ..core import coords, metrics, simulator
from ..core.coach_model import CoachModel
from ..core.evaluation import (format_table, smoothing_table, still_compensation, stillest_window, track_yaw_ar1,
                               turning_table)
from ..core.skeleton import Frame, J, MIRROR, Take
from ..core.turning import TurningSettings, run_filter
from ..errors import ConfigError, FormatError
from ..io import bvh, read_take
from ..io.bvh import bvh_to_take
from ..io.keraal import read_keraal_kinect, read_keraal_vicon
from ..io.labanotation import read_labanotation_csv

SAMPLES = Path("samples").absolute()
"""The repository's samples, relative to the working directory: ``eval`` runs in the repository root."""

SECTION_MODULES = ("kinect_retarget.cli.eval_ablation", "kinect_retarget.cli.eval_rows",
                   "kinect_retarget.cli.eval_faults", "kinect_retarget.cli.eval_chest_yaw")
"""Modules that register more sections (IK ablation, root motion, chest yaw); skipped if absent."""

SIM_CLIPS = ("bvh/scaled_131_03.bvh", "bvh/CMU_13_29.bvh")
SIM_CAMERA_YAWS = (0.0, 45.0, 90.0)
SIM_SEEDS = (1, 2, 3)
KERAAL_EXERCISES = ("CTK", "ELK", "RTK")
STILL_SECONDS = 10.0

YAW_COLUMNS = [("median", "median°", ".1f"), ("p95", "p95°", ".1f"), ("flips", "flips", "d"),
               ("turns_met", "turns met", "d"), ("turns", "turns", "d"), ("responsive", "responsive", "")]


@dataclass
class EvalContext:
    """What a section may use: where the data is, where to write, and how thorough to be."""

    samples: Path = SAMPLES
    out: Path | None = None
    seeds: tuple[int, ...] = SIM_SEEDS
    camera_yaws: tuple[float, ...] = SIM_CAMERA_YAWS
    noise: bool = True
    cached_only: bool = False
    """Sections that cache their rows (``root_bounds``) print the cached ones and bake nothing."""
    coach_model: CoachModel | None = None
    """``coach_uiprmd`` also scores with this learned coach model (``coach-model train``; never committed)."""


@dataclass
class SectionResult:
    """A section's printable text and its JSON-ready data; ``skipped`` says why it could not run."""

    text: str
    data: dict = field(default_factory=dict)
    skipped: str | None = None


@dataclass(frozen=True)
class Section:
    name: str
    description: str
    run: Callable[[EvalContext], SectionResult]


SECTIONS: dict[str, Section] = {}


def register_section(name: str, description: str):
    """Decorator: add ``func(context) -> SectionResult`` to ``eval all`` under ``name``."""
    def wrap(func):
        SECTIONS[name] = Section(name, description, func)
        return func
    return wrap


# ------------------------------------------------------------------ helpers


def world_bodies(take, body_id: str | None = None):
    """``(times (F,), positions (F, 25, 3) Blender world, states (F, 25), swaps)`` of one body of a take.

    Camera-space takes are mapped with the header's floor plane when it has
    one, else with the pose estimated from the feet (core.coords).
    """
    t, p, s = take.arrays(body_id)
    if take.header.space == "kinect_camera":
        p, s = coords.camera_pose_for(take.header, p, s).apply(p, s)
    elif take.header.space != "blender_world":
        raise ConfigError(f"take space {take.header.space!r} is neither kinect_camera nor blender_world")
    return t, p, np.asarray(s, dtype=np.int8), take.header.swaps


def _truth_for(take_path: Path, truth_path: Path | None) -> dict | None:
    if truth_path is None:
        guess = simulator.truth_path_for(take_path)
        if not guess.is_file():
            return None
        truth_path = guess
    if not truth_path.is_file():
        raise ConfigError(f"truth file {truth_path} does not exist")
    try:
        return simulator.read_truth(truth_path)
    except FormatError:
        # A plain truth (time, yaw_deg) from another tool: no camera, so the offset is fitted.
        with np.load(truth_path, allow_pickle=False) as z:
            if "time" not in z.files or "yaw_deg" not in z.files:
                raise FormatError("truth needs at least 'time' and 'yaw_deg' arrays", path=truth_path) from None
            return {"time": z["time"], "yaw_deg": z["yaw_deg"]}


def _truth_offset(truth: dict) -> float | None:
    if "camera" in truth and "floor" in truth:
        return simulator.truth_yaw_offset(truth)
    return None


def _sampled(truth_t, truth_deg, t) -> np.ndarray:
    g = np.degrees(np.unwrap(np.radians(np.asarray(truth_deg, dtype=np.float64))))
    return np.interp(t, np.asarray(truth_t, dtype=np.float64), g, left=np.nan, right=np.nan)


def _table(title: str, table: dict, columns=YAW_COLUMNS) -> str:
    return format_table(title, table, columns)


def _mean_rows(tables: list[dict]) -> dict:
    """Pool per-take rows: median of medians, max of p95, sums of flips and turns."""
    out = {}
    for row in tables[0]:
        rows = [t[row] for t in tables]
        out[row] = {"median": float(np.median([r["median"] for r in rows])),
                    "p95": float(np.max([r["p95"] for r in rows])),
                    "flips": int(sum(r["flips"] for r in rows)),
                    "turns": int(sum(r["turns"] for r in rows)),
                    "turns_met": int(sum(r["turns_met"] for r in rows)),
                    "responsive": all(r["responsive"] for r in rows)}
    return out


# ------------------------------------------------------------------ sections


@register_section("turning_sim", "turning filter on simulated BVH takes (camera 0/45/90°, several swap angles)")
def section_turning_sim(ctx: EvalContext) -> SectionResult:
    missing = [c for c in SIM_CLIPS if not (ctx.samples / c).is_file()]
    if missing:
        return SectionResult("", skipped=f"missing {', '.join(missing)} under {ctx.samples}")
    per_take, lines, pooled, frames = [], [], {}, {}
    for clip in SIM_CLIPS:
        clip_tables = []
        for cam in ctx.camera_yaws:
            for seed in ctx.seeds:
                take, truth = bvh.simulate_bvh(ctx.samples / clip, camera_yaw_deg=cam, seed=seed,
                                                     noise=ctx.noise)
                t, p, s, swaps = world_bodies(take)
                table = turning_table(t, p, s, _sampled(truth["time"], truth["yaw_deg"], t),
                                      offset_deg=simulator.truth_yaw_offset(truth), swaps=swaps, keep_errors=True)
                for row, r in table.items():
                    frames.setdefault(row, []).append(r.pop("_errors"))
                clip_tables.append(table)
                per_take.append({"clip": clip, "camera_yaw_deg": cam, "seed": seed,
                                 "swap_angle_deg": truth["swap_angle_deg"], "rows": table})
        pooled[clip] = _mean_rows(clip_tables)
        lines.append(_table(f"{clip}: {len(clip_tables)} simulated takes (median of medians, max p95, "
                            f"total flips/turns)", pooled[clip]))
    everything = _mean_rows([p["rows"] for p in per_take])
    for row, errs in frames.items():  # every frame of every take in one pool
        e = np.concatenate(errs)
        e = e[np.isfinite(e)]
        everything[row]["frames_median"] = float(np.median(e))
        everything[row]["frames_p95"] = float(np.percentile(e, 95))
    lines.append(_table(f"all {len(per_take)} simulated takes (frames_*: every frame pooled)", everything,
                        YAW_COLUMNS + [("frames_median", "frames median°", ".1f"),
                                       ("frames_p95", "frames p95°", ".1f")]))
    return SectionResult("\n\n".join(lines), {"pooled": pooled, "all": everything, "takes": per_take,
                                              "simulator_version": simulator.SIMULATOR_VERSION,
                                              "noise": ctx.noise})


BOUND_GRID = {"accel_psd": (1e3, 1e4, 1e5), "noise_deg": (0.5, 1.0, 2.0)}
"""Kalman parameters searched by ``turning_bound`` (deg²/s³ and degrees); the best pooled median is kept."""
BOUND_LINES = ("Hip", "Knee", "Ankle", "Shoulder")
"""Left/right joint pairs whose line ``turning_bound`` scores as a witness of the pelvis yaw."""


@register_section("turning_bound", "how far any filter of the raw hip line alone can get: an oracle-tuned "
                                   "Kalman filter and smoother on the simulated takes")
def section_turning_bound(ctx: EvalContext) -> SectionResult:
    """The issue's "median at most half of the raw hip line's", bounded from the other side.

    Every simulated take of ``turning_sim``; the hip line's yaw on the
    sensor's labels (``raw_hips``); the hip, knee, ankle and shoulder lines on
    the truth's labels (an oracle relabel), each as a witness of the pelvis;
    then ``core.evaluation.track_yaw_ar1`` on the oracle-labelled hip
    line, causal and non-causal, with the simulator's own noise correlation
    and the grid point whose pooled median is best on these very takes (tuned
    on the test, so optimistic). Pooled over every frame.
    """

    missing = [c for c in SIM_CLIPS if not (ctx.samples / c).is_file()]
    if missing:
        return SectionResult("", skipped=f"missing {', '.join(missing)} under {ctx.samples}")
    takes = []
    for clip in SIM_CLIPS:
        for cam in ctx.camera_yaws:
            for seed in ctx.seeds:
                take, truth = bvh.simulate_bvh(ctx.samples / clip, camera_yaw_deg=cam, seed=seed,
                                                     noise=ctx.noise)
                t, p, _, _ = world_bodies(take)
                swapped = np.asarray(truth["swapped"], dtype=bool)[:len(t)]
                relabelled = np.where(swapped[:, None, None], p[:, MIRROR], p)
                lines = {part: coords.line_yaw_deg(relabelled[:, J[part + "Left"]],
                                                      relabelled[:, J[part + "Right"]]) for part in BOUND_LINES}
                takes.append({"t": t,
                              "truth": _sampled(truth["time"], truth["yaw_deg"], t)
                              + simulator.truth_yaw_offset(truth),
                              "raw": coords.line_yaw_deg(p[:, J["HipLeft"]], p[:, J["HipRight"]]),
                              "oracle": lines["Hip"], "lines": lines})

    def pooled(estimates) -> dict:
        e = np.concatenate([np.abs(coords.wrap_deg(est - tk["truth"])) for est, tk in zip(estimates, takes)])
        e = e[np.isfinite(e)]
        return {"frames_median": float(np.median(e)), "frames_p95": float(np.percentile(e, 95))}

    rows = {"raw_hips": pooled(tk["raw"] for tk in takes)}
    for part in BOUND_LINES:  # each left/right line as a witness of the pelvis, on the truth's labels
        rows[f"{part.lower()}_line_true_labels"] = pooled(tk["lines"][part] for tk in takes)
    grid = [dict(zip(BOUND_GRID, v)) for v in product(*BOUND_GRID.values())]
    for name, smooth in (("kalman_causal", False), ("kalman_rts_noncausal", True)):
        scored = [(pooled(track_yaw_ar1(tk["t"], tk["oracle"], smooth=smooth, **g) for tk in takes), g)
                  for g in grid]
        best, params = min(scored, key=lambda sp: sp[0]["frames_median"])
        rows[name] = {**best, **params}
    raw_median = rows["raw_hips"]["frames_median"]
    for r in rows.values():
        r["of_raw"] = r["frames_median"] / raw_median
    columns = [("frames_median", "frames median°", ".2f"), ("of_raw", "of raw_hips", ".2f"),
               ("frames_p95", "frames p95°", ".1f"), ("accel_psd", "accel psd", "g"),
               ("noise_deg", "noise°", "g")]
    text = _table(f"the pelvis's witnesses and the best filter of the hip line: {len(takes)} simulated takes, "
                  f"every frame pooled; Kalman tuned on these takes", rows, columns)
    return SectionResult(text, {"rows": rows, "takes": len(takes), "grid": BOUND_GRID,
                                "simulator_version": simulator.SIMULATOR_VERSION})


@register_section("turning_keraal", "turning filter on KERAAL Kinect v2 against Vicon (real pairs)")
def section_turning_keraal(ctx: EvalContext) -> SectionResult:
    folder = ctx.samples / "keraal"
    pairs = [(folder / f"G3-Kinect-{e}-P1T1-Unknown-C-0.txt", folder / f"G3-Vicon-{e}-P1T1-Unknown-C-0.txt")
             for e in KERAAL_EXERCISES]
    if not all(k.is_file() and v.is_file() for k, v in pairs):
        return SectionResult("", skipped=f"KERAAL pairs missing under {folder}")
    lines, data = [], {}
    for (kin, vic), exercise in zip(pairs, KERAAL_EXERCISES):
        t, p, s, swaps = world_bodies(read_keraal_kinect(kin))
        vicon = read_keraal_vicon(vic)
        vb = vicon.blender_positions()
        lags = [metrics.time_lag(vicon.time, vb[:, vicon.index(vj), ax], t, p[:, J[kj], ax])
                for kj, vj in (("HandLeft", "LeftHand"), ("HandRight", "RightHand")) for ax in (0, 2)]
        lag = float(np.median(lags))
        entry = {"lag_s": lag, "vicon_frames": int(len(vicon.time)), "kinect_frames": int(len(t))}
        for part, truth, est in (("pelvis", vicon.pelvis_yaw_deg(), "yaw_deg"),
                                 ("chest", vicon.torso_yaw_deg(), "chest_yaw_deg")):
            g = _sampled(vicon.time - lag, truth, t)
            ok = np.isfinite(g)
            table = turning_table(t[ok], p[ok], s[ok], g[ok], offset_deg=None, swaps=swaps, estimate_field=est)
            entry[part] = {"truth_range_deg": float(np.ptp(g[ok])), "rows": table}
            lines.append(_table(f"KERAAL {exercise} {part} (Vicon range {np.ptp(g[ok]):.0f}°, aligned by "
                                f"hand cross-correlation: lag {lag:+.3f} s; offset = median difference)", table))
        data[exercise] = entry
    return SectionResult("\n\n".join(lines), data)


def _still_take(ctx: EvalContext):
    """A still performer: the first frame of 131_03 held for ``STILL_SECONDS``, through the simulator with noise."""
    source = bvh_to_take(ctx.samples / SIM_CLIPS[0])
    first = source.frames[0]
    fps = source.header.fps
    frames = [Frame(t=i / fps, seq=i, bodies=first.bodies) for i in range(int(STILL_SECONDS * fps))]
    return simulator.simulate_take(Take(source.header, frames), seed=7, noise=True)


@register_section("still", "still performer: filtered yaw spread with and without L_loss")
def section_still(ctx: EvalContext) -> SectionResult:
    lines, data = [], {}
    columns = [("std_without", "std without L_loss°", ".2f"), ("std_with", "std with°", ".2f"),
               ("ratio", "ratio", ".2f")]
    if (ctx.samples / SIM_CLIPS[0]).is_file():
        try:
            take, _ = _still_take(ctx)
        except ConfigError as e:
            lines.append(f"simulated still performer skipped: {e}")
        else:
            t, p, s, swaps = world_bodies(take)
            table = still_compensation(t, p, s, swaps=swaps)
            data["simulated_still"] = table
            lines.append(_table(f"simulated still performer ({STILL_SECONDS:.0f} s, simulator noise)", table, columns))
    laban = sorted((ctx.samples / "labanotation").glob("*.csv"))
    for path in laban:
        t, p, s, swaps = world_bodies(read_labanotation_csv(path))
        start, stop, excursion = stillest_window(t, p)
        table = still_compensation(t, p, s, swaps=swaps, window=(start, stop))
        data[path.name] = {"window_s": [float(t[start]), float(t[stop - 1])], "torso_range_m": excursion, **table}
        lines.append(_table(f"real Kinect v2 {path.name}: stillest 2 s ({t[start]:.1f}-{t[stop - 1]:.1f} s, torso "
                            f"joints within {excursion * 100:.1f} cm)", table, columns))
    if not data:
        return SectionResult("", skipped="no BVH or Labanotation samples")
    return SectionResult("\n\n".join(lines), data)


@register_section("smoothing", "Holt (SDK presets) and One Euro on real Labanotation takes: jitter and lag")
def section_smoothing(ctx: EvalContext) -> SectionResult:
    paths = sorted((ctx.samples / "labanotation").glob("*.csv"))
    if not paths:
        return SectionResult("", skipped=f"no Labanotation CSVs under {ctx.samples / 'labanotation'}")
    lines, data = [], {}
    columns = [("ratio", "jitter / raw", ".3f"), ("lag_frames", "lag (frames)", "d"),
               ("ratio_tracked", "tracked, no gaps", ".3f"), ("ratio_still", "still 2 s", ".3f"),
               ("ratio_bulk", "bulk 95 %", ".3f")]
    for path in paths:
        t, p, s, _ = world_bodies(read_labanotation_csv(path))
        table = smoothing_table(t, p, s)
        data[path.name] = table
        first = next(iter(table.values()))
        lines.append(_table(f"{path.name} (raw jitter {first['jitter_raw'] * 1000:.1f} mm/frame², "
                            f"{first['raw_top5_share']:.0%} of it from the largest 5 % of second differences)",
                            table, columns))
    return SectionResult("\n\n".join(lines), data)


# ------------------------------------------------------------------ commands


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="what", metavar="WHAT")
    p = sub.add_parser("turning", help="score the turning filter on one take")
    p.add_argument("take", metavar="TAKE", help="take to score (.krec or any readable recording)")
    p.add_argument("--truth", metavar="TRUTH.npz", help="ground truth (default: NAME.truth.npz beside the take)")
    p.add_argument("--json", metavar="OUT", help="write the results as JSON here")
    p.add_argument("--body", metavar="ID", help="body id to score (default: the first)")
    a = sub.add_parser("all", help="run every section and write DIR/<section>.json")
    a.add_argument("--out", metavar="DIR", required=True, help="folder for the JSON results (created)")
    a.add_argument("--sections", metavar="A,B", help=f"only these sections (default: all)")
    a.add_argument("--seeds", type=int, metavar="N", help=f"simulated seeds per camera (default {len(SIM_SEEDS)})")
    a.add_argument("--first-seed", type=int, metavar="S", default=SIM_SEEDS[0],
                   help="first simulator seed (default 1; the filter was tuned on seeds 1-10, 21-25 are held out)")
    a.add_argument("--cameras", metavar="DEG,DEG", help="simulated camera yaws in degrees (default 0,45,90; "
                   "135 and 180 start the performer back-facing)")
    a.add_argument("--no-noise", action="store_true", help="simulate without jitter, noise or dropouts")
    a.add_argument("--cached-only", action="store_true",
                   help="root_bounds: print the rows already cached in DIR/root_rows (of this code) and bake "
                        "nothing; the others are listed as not run")
    a.add_argument("--coach-model", type=Path, metavar="MODEL.npz",
                   help="coach_uiprmd: also score with this coach model (python -m kinect_retarget coach-model train)")
    sub.add_parser("list", help="list the sections of 'eval all'")


def _load_extra_sections() -> None:
    for name in SECTION_MODULES:
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name != name:
                raise


def _write_json(path: Path, data) -> None:
    tmp = path.with_name(path.name + ".part")
    tmp.write_text(json.dumps(data, indent=2, default=_json_default, allow_nan=True) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def run_turning(args: argparse.Namespace) -> int:
    take_path = Path(args.take)
    if not take_path.is_file():
        raise ConfigError(f"take {take_path} does not exist")
    take = read_take(take_path)
    t, p, s, swaps = world_bodies(take, args.body)
    truth = _truth_for(take_path, Path(args.truth) if args.truth else None)
    if truth is None:
        out = run_filter(t, p, s, TurningSettings(swaps=swaps))
        summary = {"frames": int(len(t)), "yaw_range_deg": float(np.ptp(out["yaw_deg"])),
                   "region_changes": int(np.count_nonzero(np.diff(out["region"]))),
                   "calibrated": bool(out["calibrated"][-1]), "final_yaw_deg": float(out["yaw_deg"][-1])}
        print(f"{take_path.name}: no truth (give --truth TRUTH.npz to score); robust filter: "
              + ", ".join(f"{k} {v:.1f}" if isinstance(v, float) else f"{k} {v}" for k, v in summary.items()))
        result = {"take": str(take_path), "truth": None, "summary": summary}
    else:
        g = _sampled(truth["time"], truth["yaw_deg"], t)
        ok = np.isfinite(g)
        if ok.sum() < 3:
            raise ConfigError(f"the truth's time range does not cover the take {take_path}")
        offset = _truth_offset(truth)
        table = turning_table(t[ok], p[ok], s[ok], g[ok], offset_deg=offset, swaps=swaps)
        how = "offset from the camera pose" if offset is not None else "offset = median difference"
        print(_table(f"{take_path.name}: {int(ok.sum())} frames, {how}", table))
        result = {"take": str(take_path), "offset_known": offset is not None, "rows": table}
    if args.json:
        _write_json(Path(args.json), result)
    return 0


def run_all(args: argparse.Namespace) -> int:
    _load_extra_sections()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    names = list(SECTIONS)
    if args.sections:
        names = [n.strip() for n in args.sections.split(",") if n.strip()]
        unknown = [n for n in names if n not in SECTIONS]
        if unknown:
            raise ConfigError(f"unknown section(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    model = None if args.coach_model is None else CoachModel.load(args.coach_model)  # refused before any section
    ctx = EvalContext(out=out, noise=not args.no_noise, cached_only=args.cached_only, coach_model=model)
    if args.seeds is not None or args.first_seed != SIM_SEEDS[0]:
        n = len(SIM_SEEDS) if args.seeds is None else args.seeds
        if n < 1:
            raise ConfigError(f"--seeds {n}: need at least 1")
        ctx.seeds = tuple(range(args.first_seed, args.first_seed + n))
    if args.cameras:
        try:
            ctx.camera_yaws = tuple(float(c) for c in args.cameras.split(",") if c.strip())
        except ValueError:
            raise ConfigError(f"--cameras {args.cameras!r}: give degrees separated by commas, e.g. 0,45,90") from None
        if not ctx.camera_yaws:
            raise ConfigError("--cameras: give at least one camera yaw")
    summary = {}
    for name in names:
        section = SECTIONS[name]
        result = section.run(ctx)
        print(f"== {name}: {section.description}")
        print(result.text if result.skipped is None else f"skipped: {result.skipped}")
        print()
        summary[name] = {"skipped": result.skipped, **result.data}
        _write_json(out / f"{name}.json", summary[name])
    _write_json(out / "eval.json", summary)
    print(f"wrote {out / 'eval.json'}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.what == "turning":
        return run_turning(args)
    if args.what == "all":
        return run_all(args)
    if args.what == "list":
        _load_extra_sections()
        for s in SECTIONS.values():
            print(f"{s.name:16s} {s.description}")
        return 0
    raise ConfigError("eval needs WHAT: turning TAKE, all --out DIR, or list")
