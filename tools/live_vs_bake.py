"""Live capture against ``bake`` on the glTF-imported Mixamo fixture: prints how far the Hips (and the feet) of
the two paths are apart, frame by frame, on the first frames of a take.

    .venv/bpy45/bin/python tools/live_vs_bake.py [--ik] [--frames 90] [--calibrated] [--source FBX] [TAKE]

``--source``: the character put through the glTF round trip (``test_blend.variants``): the generated
Mixamo fixture by default, or an ``.fbx`` such as ``../shared/data/mixamo/YBot.fbx``.

Live capture runs through the real reader subprocess with every frame posed in order
(``tests/blender/live_drive.py``). ``--calibrated`` gives the live slot the bake's performer hip
height (as the sidebar's T-pose calibration would): then both measure σ alike and any gap is the
chain's. Without it, live root motion measures the performer on the first second it sees, the bake on
the whole take; the Hips are also compared in the σ-normalised frame (offset from the root's rest
head over σ), where only that measurement's ground reference differs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.takes.headless import bake_results  # noqa: E402
from kinect_retarget.cli.eval_root import baked_heads  # noqa: E402
from kinect_retarget.core.rootmotion import root_rig_for  # noqa: E402
from kinect_retarget.core.skeleton import Take  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from test_blend import variants  # noqa: E402
from tests.blender.live_drive import capture  # noqa: E402

DEFAULT_TAKE = REPO / "samples" / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("take", nargs="?", default=str(DEFAULT_TAKE))
    ap.add_argument("--ik", action="store_true")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--calibrated", action="store_true")
    ap.add_argument("--source", default="mixamo", help="fixture name or .fbx path of the character")
    args = ap.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="live_vs_bake_"))
    full = read_take(args.take)
    krec = work / "take.krec"
    write_krec(krec, Take(full.header, full.frames[:args.frames]))
    rig = variants.build_variant("gltf", work, source=args.source)
    baked = bake_results(krec, rig, use_ik=args.ik, report=lambda _m: None)
    bake = baked_heads(baked)[0]
    root = root_rig_for(baked.rig)
    calibration = {"performer_hip_height": root.hip_height / baked.sigmas[0]} if args.calibrated else {}
    bpy.ops.wm.open_mainfile(filepath=str(rig))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    run = capture([SlotConfig(obj.name, use_ik=args.ik, calibration=calibration)], krec)
    live = run.heads[0]
    r = run.frame[0].root
    gap = np.linalg.norm(live[:, r] - bake[:, r], axis=-1)
    base = np.array([root.head_world[0], root.head_world[1], root.ankle_z])
    norm = np.linalg.norm((live[:, r] - base) / run.sigma[0] - (bake[:, r] - base) / baked.sigmas[0], axis=-1)
    feet = [i for i, n in enumerate(baked.rig.rest.bone_names) if n.endswith(("LeftFoot", "RightFoot"))]
    feet_gap = np.linalg.norm(live[:, feet] - bake[:, feet], axis=-1).max(-1)
    print(f"{Path(args.take).name} on {Path(args.source).name} (glTF), {run.frames} frames live (of {args.frames}), IK {'on' if args.ik else 'off'}, "
          f"{'calibrated' if args.calibrated else 'own measurement'}")
    print(f"sigma live {run.sigma[0]:.4f}  bake {baked.sigmas[0]:.4f}")
    print(f"Hips gap m: max {gap.max():.2e} (frame {int(gap.argmax())}), median {np.median(gap):.2e}")
    print(f"Hips gap in the sigma-normalised frame m: max {norm.max():.2e}, after the 30 calibration frames "
          f"{norm[30:].max():.2e}")
    print(f"feet gap m: max {feet_gap.max():.3f}, median {np.median(feet_gap):.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
