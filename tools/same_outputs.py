"""Do two versions of the code bake the same outputs? Bake a fixed set of real takes with one persistent
batch worker per rig, then compare two such output folders: every dump array by array (bit for bit,
NaN where NaN) and every BVH text exactly.

    .venv/bpy45/bin/python tools/same_outputs.py bake CHECKOUT OUT     # bake with CHECKOUT's code
    .venv/bpy45/bin/python tools/same_outputs.py compare OUT_A OUT_B   # exit status 1 on any difference

How a speed change is checked: ``git archive HEAD | tar -x -C /tmp/before``, then ``bake /tmp/before
/tmp/a`` and ``bake . /tmp/b`` (on ``.venv/bpy45`` and again on ``.venv/bpy50``), then ``compare /tmp/a
/tmp/b``. The takes differ in source format, performer count, joint set and length, and are baked one
after the other on one worker, as a batch does: labanotation and KeRaaL Kinect v2 takes, the two-body
CSV and NTU-format samples, and, when ``../shared/data`` is present, a real NTU RGB+D take and the
Mixamo Y Bot through Blender's FBX importer.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "samples"
SHARED = REPO.parent / "shared" / "data"
TAKES = [SAMPLES / "labanotation" / "Ges01_wavehand.csv", SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt",
         SAMPLES / "generic" / "two_bodies.csv", SAMPLES / "ntu" / "synthetic_two_body.skeleton",
         SHARED / "ntu" / "S001C001P001R001A011.skeleton", SAMPLES / "labanotation" / "Ges04_comehere.csv"]
FBX_RIG = SHARED / "mixamo" / "YBot.fbx"


def bake(checkout: Path, out: Path) -> None:
    """Every take onto the checkout's ``test_blend/mixamo.blend``, the first three onto the Y Bot FBX too."""
    sys.path.insert(0, str(checkout))
    import bpy  # noqa: F401 - the worker needs Blender

    from kinect_retarget import batch_worker
    from kinect_retarget.batch import BakeOptions

    takes = [t for t in TAKES if t.is_file()]
    rigs = [(checkout / "test_blend" / "mixamo.blend", takes)] + ([(FBX_RIG, takes[:3])] if FBX_RIG.is_file() else [])
    for rig, chosen in rigs:
        options = asdict(BakeOptions(rig=str(rig), bvh=True))
        worker = batch_worker.Worker(str(rig))
        for i, take in enumerate(chosen):
            name = f"{rig.stem}_{i}_{take.stem}"
            folder = out / name
            folder.mkdir(parents=True, exist_ok=True)
            worker.bake({"id": i, "take": str(take), "out_dir": str(folder), "name": name, "options": options},
                        lambda message: None)
            print(f"baked {name}", file=sys.stderr)


def compare(a: Path, b: Path) -> list[str]:
    """One line per difference between output folders ``a`` and ``b`` (empty: the same outputs)."""
    problems, files = [], 0
    for fa in sorted(a.rglob("*")):
        if fa.suffix not in (".npz", ".bvh"):
            continue
        files += 1
        fb = b / fa.relative_to(a)
        if not fb.is_file():
            problems.append(f"{fb}: missing")
        elif fa.suffix == ".bvh":
            if fa.read_text() != fb.read_text():
                problems.append(f"{fa.name}: BVH text differs")
        else:
            da, db = np.load(fa), np.load(fb)
            if sorted(da.files) != sorted(db.files):
                problems.append(f"{fa.name}: arrays {sorted(da.files)} against {sorted(db.files)}")
                continue
            for key in da.files:
                x, y = da[key], db[key]
                if x.shape != y.shape:
                    problems.append(f"{fa.name} {key}: shape {x.shape} against {y.shape}")
                elif x.dtype.kind in "fc":
                    if not np.array_equal(x, y, equal_nan=True):
                        gap = np.nanmax(np.abs(x - y), initial=0.0)
                        problems.append(f"{fa.name} {key}: not bit for bit equal (up to {gap:.3g} apart)")
                elif not np.array_equal(x, y):
                    problems.append(f"{fa.name} {key}: differs")
    if files == 0:
        problems.append(f"{a}: no dump or BVH to compare")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("bake")
    p.add_argument("checkout", type=Path)
    p.add_argument("out", type=Path)
    p = sub.add_parser("compare")
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    args = parser.parse_args(argv)
    if args.command == "bake":
        bake(args.checkout.resolve(), args.out.resolve())
        return 0
    problems = compare(args.a, args.b)
    for line in problems:
        print(line)
    print(f"{'the same outputs' if not problems else f'{len(problems)} difference(s)'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
