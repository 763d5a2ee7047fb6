"""Generate the test rigs (armature + simple skinned body mesh) from committed data.

Run with either bpy venv to write every fixture as a .blend:

    .venv/bpy45/bin/python test_blend/make_fixtures.py [--out DIR] [NAME ...]

or build one into the current Blender file without touching disk:

    from test_blend.make_fixtures import make_fixture
    arm = make_fixture("mixamo")          # -> bpy armature object

The Mixamo rigs come from ``data/ybot_rest.json``, measured from the real
``YBot.fbx`` by ``measure_ybot.py``; no Mixamo mesh data is used (the body is
capsules built here).  The Rigify, Unreal and non-humanoid rigs are hand-built
(see ``rigs.py`` and README.md).  ``FIXTURES`` lists every name.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import bpy

if __package__ in (None, ""):
    # Run as a script: make ``test_blend`` importable as a package.
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from test_blend.build import build_rig  # noqa: E402  (after the sys.path fix above)
from test_blend.rigs import FIXTURES, SAVED_FIXTURES, RigSpec, fixture_spec, mixamo_spec  # noqa: E402

__all__ = ["FIXTURES", "SAVED_FIXTURES", "RigSpec", "build_rig", "fixture_spec", "make_fixture", "make_mixamo",
           "mixamo_spec", "save_fixture", "main"]

HERE = Path(__file__).resolve().parent


def make_fixture(name: str, *, collection: bpy.types.Collection | None = None,
                 with_mesh: bool = True) -> bpy.types.Object:
    """Build fixture ``name`` (one of ``FIXTURES``) into the current file; returns the armature object.

    The armature object is named after the fixture's spec (``Armature`` for
    the Mixamo rigs, as the FBX importer names it), its mesh ``<name>_body``
    is parented to it with an Armature modifier and one vertex group per
    deforming bone.  Pose bones use quaternion rotation, as an FBX import does.
    """
    return build_rig(fixture_spec(name), collection=collection, with_mesh=with_mesh)


def make_mixamo(prefix: str = "mixamorig:", **options) -> bpy.types.Object:
    """A Mixamo rig with any bone-name prefix and options of ``rigs.mixamo_spec`` (proportions, style, …)."""
    return build_rig(mixamo_spec(prefix=prefix, **options))


def save_fixture(name: str, out_dir: Path) -> Path:
    """Write fixture ``name`` alone into ``out_dir/<name>.blend`` (compressed); returns the path."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.preferences.filepaths.save_version = 0  # no .blend1 backups beside the fixtures
    make_fixture(name)
    path = Path(out_dir) / f"{name}.blend"
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=str(path), compress=True)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Generate the test-rig .blend files.")
    parser.add_argument("--out", type=Path, default=HERE, help="output folder (default: test_blend/)")
    parser.add_argument("names", nargs="*", help=f"fixtures to write, of {', '.join(FIXTURES)} "
                        f"(default: {', '.join(SAVED_FIXTURES)})")
    args = parser.parse_args(argv)
    unknown = [n for n in args.names if n not in FIXTURES]
    if unknown:
        print(f"unknown fixture(s) {', '.join(unknown)}; choose from {', '.join(FIXTURES)}", file=sys.stderr)
        return 2
    for name in args.names or SAVED_FIXTURES:
        path = save_fixture(name, args.out)
        print(f"{path}  {path.stat().st_size / 1024:.0f} KiB")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]))
