"""``batch``: bake many takes with the ``bake`` command's options, on a process pool or a Dask cluster."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..batch import BakeOptions, Limits, run_batch


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("takes", metavar="MANIFEST_OR_GLOB",
                   help="a manifest JSON ([{\"file\": …}, …]), a .txt list of paths, or a glob ('takes/**/*.krec')")
    p.add_argument("--rig", required=True, help="rig file (.blend, .fbx, .glb) every take is baked onto")
    p.add_argument("--out", required=True, type=Path, help="output folder: one sub-folder per take + summary")
    p.add_argument("--jobs", type=int, default=None, help="concurrent Blender workers (default: the cores)")
    p.add_argument("--root", metavar="FOLDER",
                   help="takes a manifest names must lie under this folder (default: the manifest's own folder)")
    p.add_argument("--process-per-take", action="store_true",
                   help="a fresh Blender process per take instead of persistent workers (slower; for comparison)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit to an existing Dask scheduler, e.g. tcp://10.0.0.5:8786, instead of local processes")
    p.add_argument("--armature")
    p.add_argument("--preset", default="auto")
    p.add_argument("--body", type=int)
    p.add_argument("--no-filter", action="store_true")
    p.add_argument("--no-ik", action="store_true")
    p.add_argument("--no-root", action="store_true")
    p.add_argument("--no-compress", action="store_true",
                   help="save the .blend files uncompressed (faster to write, several times larger)")
    p.add_argument("--no-dump", action="store_true", help="do not write the .npz dump of each take")
    p.add_argument("--bvh", action="store_true", help="also export <take>.bvh")
    p.add_argument("--fbx", action="store_true", help="also export <take>.fbx")
    p.add_argument("--timeout", type=float, default=120.0, metavar="S",
                   help="seconds a take may take, plus --timeout-per-frame per frame (default: 120)")
    p.add_argument("--timeout-per-frame", type=float, default=0.1, metavar="S",
                   help="added to a take's time limit per frame (default: 0.1)")
    p.add_argument("--recycle-after", type=int, default=500, metavar="N",
                   help="replace a persistent worker after N takes (default: 500)")
    p.add_argument("--worker-memory-mb", type=float, default=4096.0, metavar="MB",
                   help="replace a worker whose resident memory passes MB after a take (default: 4096)")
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
                          no_filter=args.no_filter, no_ik=args.no_ik, no_root=args.no_root,
                          no_compress=args.no_compress, body=args.body,
                          dump=not args.no_dump, bvh=args.bvh, fbx=args.fbx)
    if args.timeout <= 0 or args.timeout_per_frame < 0 or args.recycle_after < 1 or args.worker_memory_mb <= 0:
        print("error: --timeout, --recycle-after and --worker-memory-mb must be positive", file=sys.stderr)
        return 2
    limits = Limits(timeout=args.timeout, timeout_per_frame=args.timeout_per_frame,
                    recycle_after=args.recycle_after, memory_mb=args.worker_memory_mb)
    results = run_batch(args.takes, args.out, options, jobs=args.jobs, scheduler=args.scheduler,
                        progress=not args.no_progress, limits=limits, root=args.root,
                        persistent=not args.process_per_take)
    counts: dict[str, int] = {}
    for r in results:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    print(f"{len(results)} takes: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items()))
          + f"; summary in {args.out / 'summary.json'}")
    return 0 if not counts.get("failed") else 2
