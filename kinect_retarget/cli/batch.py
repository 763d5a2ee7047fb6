"""``batch``: bake many takes with the ``bake`` command's options, on a process pool or a Dask cluster."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..batch import BakeOptions, run_batch


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("takes", metavar="MANIFEST_OR_GLOB",
                   help="a manifest JSON ([{\"file\": …}, …]), a .txt list of paths, or a glob ('takes/**/*.krec')")
    p.add_argument("--rig", required=True, help="rig file (.blend, .fbx, .glb) every take is baked onto")
    p.add_argument("--out", required=True, type=Path, help="output folder: one sub-folder per take + summary")
    p.add_argument("--jobs", type=int, default=None, help="concurrent Blender processes (default: the cores)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit to an existing Dask scheduler, e.g. tcp://10.0.0.5:8786, instead of local processes")
    p.add_argument("--armature")
    p.add_argument("--preset", default="auto")
    p.add_argument("--body", type=int)
    p.add_argument("--no-filter", action="store_true")
    p.add_argument("--no-ik", action="store_true")
    p.add_argument("--no-root", action="store_true")
    p.add_argument("--no-dump", action="store_true", help="do not write the .npz dump of each take")
    p.add_argument("--bvh", action="store_true", help="also export <take>.bvh")
    p.add_argument("--fbx", action="store_true", help="also export <take>.fbx")
    p.add_argument("--timeout", type=float, default=3600.0, help="seconds one take may take")
    p.add_argument("--no-progress", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.jobs is not None and args.jobs < 1:
        print("error: --jobs must be at least 1", file=sys.stderr)
        return 2
    if args.scheduler and args.jobs is not None:
        print("error: --jobs and --scheduler exclude each other (the cluster decides)", file=sys.stderr)
        return 2
    rig = Path(args.rig)
    if not rig.is_file():
        print(f"error: rig file {rig} not found", file=sys.stderr)
        return 2
    options = BakeOptions(rig=str(rig.resolve()), armature=args.armature, preset=args.preset,
                          no_filter=args.no_filter, no_ik=args.no_ik, no_root=args.no_root, body=args.body,
                          dump=not args.no_dump, bvh=args.bvh, fbx=args.fbx)
    results = run_batch(args.takes, args.out, options, jobs=args.jobs, scheduler=args.scheduler,
                        progress=not args.no_progress, timeout=args.timeout)
    counts: dict[str, int] = {}
    for r in results:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    print(f"{len(results)} takes: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
          + f"; summary in {args.out / 'summary.json'}")
    return 0 if not counts.get("failed") else 2
