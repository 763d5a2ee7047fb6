"""``score``: coach mode offline — score a recorded take against a reference exercise (docs/DESIGN.md#command-line)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from .. import coach_report
from ..core import coach_model
from ..errors import ConfigError
from ..io import read_take
from ..io.manifest import world_arrays


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("take", type=Path, help="the performance: any take the io layer reads")
    p.add_argument("--reference", required=True,
                   help="a bundled exercise (" + ", ".join(coach_report.bundled_references()) + "), a reference "
                        ".npz, or a take/BVH whose --ref-start..--ref-end is one repetition")
    p.add_argument("--ref-start", type=float, help="start of the reference repetition, s")
    p.add_argument("--ref-end", type=float, help="end of the reference repetition, s")
    p.add_argument("--body", type=int, default=0, help="which body of the take (order of appearance)")
    p.add_argument("--seated", action="store_true", help="a seated exercise: the legs are not scored")
    p.add_argument("--json", type=Path, help="write the score JSON here")
    p.add_argument("--report", type=Path, metavar="DIR",
                   help="also write a session folder (summary.json, repetitions.csv, report.html) under DIR")
    p.add_argument("--save-reference", type=Path, metavar="REF.npz", help="save the reference for reuse")
    p.add_argument("--coach-model", type=Path, metavar="MODEL.npz",
                   help="a learned model of correct repetitions (coach-model train) for the overall score")
    p.add_argument("--exercise", help="which exercise of --coach-model (default: its only one, or the one whose "
                                      "name starts the reference's name)")


def run(args: argparse.Namespace) -> int:
    ref = coach_report.load_reference(args.reference, start=args.ref_start, end=args.ref_end, seated=args.seated)
    if args.save_reference:
        ref.save(args.save_reference)
    model = None
    if args.coach_model is not None:
        model = coach_model.CoachModel.load(args.coach_model).select(args.exercise, ref.name)
        if ref.pose is None:
            raise ConfigError(f"reference {ref.name!r} has no pose: a coach model scores the pose")
    elif args.exercise is not None:
        raise ConfigError("--exercise names an exercise of --coach-model; give --coach-model too")
    take = read_take(args.take)
    t, p, s = world_arrays(take, args.body)
    summary, ts, angles = coach_report.score_arrays(ref, t, p, s, model=model, **coach_report.sensor_flags(take))
    if model is not None:
        summary["coach_model"] = model.name
    print(f"{ref.name}: overall {summary['overall']:.0f}/100 over {len(summary['repetitions'])} repetitions"
          + ("" if model is None else f" (coach model {model.name})"))
    for i, r in enumerate(summary["repetitions"], 1):
        print(f"  {i:2d}  {r['start']:6.1f}–{r['end']:6.1f} s  score {r['score']:5.1f}  {r['hint']}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(summary, indent=2))
    if args.report:
        out = coach_report.save_session(args.report, ref, summary, ts, angles, take=args.take)
        print(f"report: {out / 'report.html'}")
    return 0
