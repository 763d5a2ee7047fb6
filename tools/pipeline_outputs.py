"""Do two versions of the code give the same per-frame pipeline outputs? No Blender: the numpy pipeline
(gate, turning filter, smoothing, chest and face drive, retarget, root motion) over real takes, both as
``bake`` runs it (``PerformerPipeline.run`` over the whole take) and as live capture does (``process_many``
a frame at a time, every performer of a take on one rig), then compare two such dumps array by array.

    .venv/bpy45/bin/python tools/pipeline_outputs.py dump CHECKOUT OUT.npz   # run with CHECKOUT's code
    .venv/bpy45/bin/python tools/pipeline_outputs.py compare A.npz B.npz      # exit status 1 on a difference

``compare`` reports every array that is not bit for bit equal, and fails when one is more than 1e-12
apart (NaN where NaN). The takes are the repository's ``samples/`` (labanotation, KeRaaL, the two-body
CSV, NTU and MSR format, UI-PRMD positions, the BVH takes simulated as a Kinect would see them) and,
when ``../shared/data`` is present, its real Kinect takes (labanotation, KeRaaL, NTU RGB+D, a share of
MSR Action3D). Each runs with ``bake``'s settings (One Euro smoothing) and with the live default (no
smoothing); one take runs again with a made-up face yaw so the neck–head twist is exercised, and is
retargeted onto every fixture rig of ``test_blend/rigs.py`` (humanoid and not).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
SHARED = REPO.parent / "shared" / "data"
TOLERANCE = 1e-12


def take_paths() -> list[Path]:
    """The takes, in a fixed order: the samples', then the shared real data's (when present)."""
    s = REPO / "samples"
    paths = sorted((s / "labanotation").glob("*.csv")) + sorted((s / "keraal").glob("G3-Kinect-*.txt"))
    paths += [s / "generic" / "two_bodies.csv", s / "ntu" / "synthetic_two_body.skeleton",
              s / "msr_action3d" / "a01_s99_e01_skeleton3D.txt", s / "ui_prmd" / "synthetic_m00_s00_e01_positions.txt"]
    paths += sorted((s / "bvh").glob("*.bvh"))
    if SHARED.is_dir():
        paths += sorted((SHARED / "kinect_v2" / "labanotation").glob("*.csv"))
        paths += sorted((SHARED / "kinect_v2_vicon" / "keraal").glob("G3-Kinect-*.txt"))
        paths += sorted((SHARED / "ntu").glob("*.skeleton"))
        paths += sorted((SHARED / "msr_action3d").glob("*_s0[1-3]_e01_skeleton3D.txt"))
    return [p for p in paths if p.is_file()]


def dump(checkout: Path, out: Path) -> None:
    """Every take's pipeline outputs with ``checkout``'s code, into one ``.npz``."""
    sys.path.insert(0, str(checkout))
    sys.path.insert(1, str(REPO))  # ``bench`` and ``test_blend`` when the checkout lacks them
    from bench.synthetic import default_benchmark_rig
    from kinect_retarget.core.coords import take_camera_pose
    from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, process_many
    from kinect_retarget.core.plausibility import untangle_ids
    from kinect_retarget.io import read_take

    rig = default_benchmark_rig()
    arrays: dict[str, np.ndarray] = {}
    for n, path in enumerate(take_paths()):
        take = read_take(path)
        ids = list(take.body_ids)
        if not take.frames or not ids:
            continue
        camera = take_camera_pose(take)
        times = np.array([f.t for f in take.frames], dtype=np.float64)
        bodies = [take.arrays(b)[1:] for b in ids]
        if len(bodies) > 1:
            pos, sts, _ = untangle_ids(np.stack([b[0] for b in bodies]), np.stack([b[1] for b in bodies]))
            bodies = list(zip(pos, sts))
        faces = [take.face_yaws(b) for b in ids]
        runs = [("bake", "one_euro", faces), ("live", "none", faces)]
        if n == 0:  # a face that turns: the neck-head twist
            runs.append(("face", "one_euro", [30.0 * np.sin(times * 1.3) + 5.0 for _ in ids]))
        for kind, smoothing, face in runs:
            settings = PipelineSettings(smoothing=smoothing, swaps_when_back_facing=take.header.swaps)
            key = f"{n:02d}_{path.stem}_{kind}"
            if kind == "live":
                pipes = [PerformerPipeline(rig, settings, camera=camera) for _ in ids]
                pos = np.stack([b[0] for b in bodies])
                sts = np.stack([b[1] for b in bodies])
                frames = []
                for i, t in enumerate(times):
                    yaw = [None if f is None else float(f[i]) for f in face]
                    frames.append(process_many(pipes, float(t), pos[:, i], sts[:, i], yaw))
                for k in range(len(ids)):
                    rows = [fr[k] for fr in frames]
                    arrays[f"{key}_{k}_quats"] = np.stack([r.quats for r in rows])
                    arrays[f"{key}_{k}_root"] = np.stack([np.full(3, np.nan) if r.root_location is None
                                                          else r.root_location for r in rows])
                    arrays[f"{key}_{k}_joints"] = np.stack([r.filtered_joints for r in rows])
                    arrays[f"{key}_{k}_states"] = np.stack([r.filtered_states for r in rows])
                    arrays[f"{key}_{k}_scalars"] = np.array(
                        [[r.yaw_deg, r.yaw_correction_deg, np.nan if r.chest_yaw_deg is None else r.chest_yaw_deg,
                          r.head_twist_deg, float(r.rejected is not None)] for r in rows])
                continue
            origin = None
            for k, (p, s) in enumerate(bodies):
                pipe = PerformerPipeline(rig, settings, camera=camera)
                res = pipe.run(times, p, s, origin=origin, face_yaw=face[k])
                if pipe.root is not None and origin is None:
                    origin = pipe.root.origin
                for name in ("quats", "root_location", "yaw_deg", "valid", "yaw_correction_deg", "filtered_joints",
                             "filtered_states", "chest_yaw_deg", "head_twist_deg"):
                    value = getattr(res, name)
                    if value is not None:
                        arrays[f"{key}_{k}_{name}"] = np.asarray(value)
                arrays[f"{key}_{k}_sigma"] = np.array([np.nan if pipe.root is None else float(pipe.root.sigma)])
        print(f"{path.name}: {len(times)} frames, {len(ids)} bodies", file=sys.stderr)
        if n == 0:
            first = (times, bodies[0][0], bodies[0][1], camera)
    arrays.update(fixture_retargets(*first))
    np.savez(out, **arrays)


def fixture_retargets(times, positions, states, camera) -> dict[str, np.ndarray]:
    """``retarget_frames`` of one take onto every fixture rig of ``test_blend/rigs.py`` (its preset found
    as ``bake`` finds it; the non-humanoid ones remap directions), whole and a frame at a time, with every
    fourth frame's left arm and right leg lost, and with a yaw correction and a head twist."""
    from kinect_retarget.core.retarget import bind_preset, retarget_frames
    from kinect_retarget.core.skeleton import J
    from test_blend.rigs import FIXTURES, fixture_rest

    world, wst = camera.apply(positions, states)
    wst = wst.copy()
    lost = [J[n] for n in ("ElbowLeft", "WristLeft", "KneeRight", "AnkleRight")]
    wst[::4, lost] = 0
    corr = np.radians(20.0 * np.sin(times))
    head = np.radians(25.0 * np.cos(times * 0.7))
    out = {}
    for name in FIXTURES:
        rig, _ = bind_preset(fixture_rest(name))
        whole = retarget_frames(rig, world, wst, yaw_correction=corr, head_twist=head)
        out[f"rig_{name}_local"], out[f"rig_{name}_world"] = whole.local, whole.world
        out[f"rig_{name}_valid"] = whole.valid
        frames, last = [], None
        for i in range(len(times)):
            res = retarget_frames(rig, world[i][None, None], wst[i][None, None], yaw_correction=corr[i:i + 1, None],
                                  initial=last, head_twist=head[i:i + 1, None])
            last = res.local[:, 0][:, rig.mapped]
            frames.append(res.local[0, 0])
        out[f"rig_{name}_live"] = np.stack(frames)
    return out


def compare(a: Path, b: Path) -> tuple[list[str], list[str]]:
    """``(differences over the tolerance, arrays within it but not bit for bit equal)`` of two dumps."""
    da, db = np.load(a), np.load(b)
    problems, inexact = [], []
    if sorted(da.files) != sorted(db.files):
        problems.append(f"arrays differ: {sorted(set(da.files) ^ set(db.files))}")
    for key in sorted(set(da.files) & set(db.files)):
        x, y = da[key], db[key]
        if x.shape != y.shape or x.dtype != y.dtype:
            problems.append(f"{key}: {x.dtype}{x.shape} against {y.dtype}{y.shape}")
        elif np.array_equal(x, y, equal_nan=x.dtype.kind == "f"):
            continue
        elif x.dtype.kind != "f" or not np.allclose(x, y, rtol=0.0, atol=TOLERANCE, equal_nan=True):
            gap = np.nanmax(np.abs(x - y)) if x.dtype.kind == "f" else "not equal"
            problems.append(f"{key}: up to {gap} apart")
        else:
            inexact.append(f"{key}: up to {np.nanmax(np.abs(x - y)):.3g} apart")
    return problems, inexact


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("command", choices=("dump", "compare"))
    ap.add_argument("first", type=Path, help="dump: the checkout whose code runs; compare: dump A")
    ap.add_argument("second", type=Path, help="dump: the .npz written; compare: dump B")
    args = ap.parse_args(argv)
    if args.command == "dump":
        dump(args.first.resolve(), args.second)
        return 0
    problems, inexact = compare(args.first, args.second)
    for line in problems + inexact:
        print(line)
    n = len(np.load(args.first).files)
    print(f"{n} arrays: {len(problems)} over {TOLERANCE:g}, {len(inexact)} within it but not bit for bit equal")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
