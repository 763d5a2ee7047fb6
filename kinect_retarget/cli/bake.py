"""``bake``: retarget a take onto a rig headless and save .blend (and optionally .bvh, .fbx, a .npz dump).

``python -m kinect_retarget bake INPUT --rig RIG.(blend|fbx|glb) [--armature NAME]
[--preset auto|NAME] [--no-filter] [--no-ik] [--no-root] [--body N] --out OUT.blend [--no-compress]
[--bvh OUT.bvh] [--fbx OUT.fbx] [--dump OUT.npz]`` (docs/DESIGN.md#command-line). Needs the bpy module.
"""

from __future__ import annotations

import sys

from ..errors import ConfigError


def add_arguments(parser) -> None:
    parser.add_argument("input", metavar="INPUT", help="take: .krec, NTU .skeleton, Kinect CSV, KERAAL .txt, BVH ...")
    parser.add_argument("--rig", required=True, help="character: .blend, .fbx, .glb or .gltf")
    parser.add_argument("--armature", help="armature object to drive (default: the only one in the file)")
    parser.add_argument("--preset", default="auto", help="bone-mapping preset name or .json path (default: auto)")
    parser.add_argument("--no-filter", action="store_true", help="no turning filter / back-facing relabel")
    parser.add_argument("--no-ik", action="store_true", help="FK only: no IK refinement (foot locking, reach, limits)")
    parser.add_argument("--smoothing", choices=("one_euro", "holt", "none"), default="one_euro",
                        help="jitter smoothing before the turning filter (default: one_euro)")
    parser.add_argument("--no-root", action="store_true", help="no root motion: the root bone stays in place")
    parser.add_argument("--body", help="only this body (its id, or its index in order of appearance)")
    parser.add_argument("--out", required=True, help="output .blend")
    parser.add_argument("--no-compress", action="store_true",
                        help="save the .blend uncompressed (default: compressed when the rig file is)")
    parser.add_argument("--bvh", help="also export BVH (one file per performer)")
    parser.add_argument("--fbx", help="also export FBX")
    parser.add_argument("--dump", help="also write the evaluated pose arrays (.npz, docs/DESIGN.md#command-line)")


def run(args) -> int:
    if not str(args.out).lower().endswith(".blend"):
        raise ConfigError(f"--out {args.out}: give a .blend path")
    try:
        from ..blender.takes import headless as bake_cli
    except ImportError as e:
        if e.name not in ("bpy", "mathutils"):
            raise
        raise ConfigError(f"bake needs Blender's bpy module ({e}); run it with a bpy Python, e.g. "
                          ".venv/bpy45/bin/python -m kinect_retarget bake ...") from None
    summary = bake_cli.bake(args.input, args.rig, out=args.out, armature=args.armature, preset=args.preset,
                            use_filter=not args.no_filter, use_root=not args.no_root, use_ik=not args.no_ik,
                            smoothing=args.smoothing, body=args.body,
                            bvh=args.bvh, fbx=args.fbx, dump=args.dump, compress=False if args.no_compress else None,
                            report=lambda line: print(line, file=sys.stderr))
    print(f"baked {len(summary.bodies)} performer(s) × {summary.frames} frames onto "
          f"{', '.join(summary.armatures)} with preset {summary.preset!r}"
          + (f" (prefix {summary.prefix!r})" if summary.prefix else ""))
    for path in summary.outputs:
        print(f"wrote {path}")
    return 0
