"""Per-frame cost of two (or more) versions of the code, alternating in one run (CPU and wall ms): the online
coach's push, or the live core pipeline's frame.

    .venv/bpy45/bin/python tools/coach_cost_ab.py BEFORE AFTER [--rounds 3] [--frames 1800]
    .venv/bpy45/bin/python tools/coach_cost_ab.py BEFORE AFTER --part core --performers 6 --frames 300

BEFORE and AFTER are checkouts (``git archive <commit> | tar -x -C /tmp/before``, or ``.``); more may follow.
Each round times each version in a fresh process. ``--part coach`` (the default): ``OnlineCoach.push`` with
the bundled ``squat`` reference on the deterministic moving body of ``bench.core_bench.synthetic_bodies`` at
30 fps, the same loop as ``bench.core_bench.coach_cost`` (kept here so an older checkout without its CPU
figure is timed alike). ``--part core``: ``process_many`` over ``--performers`` such bodies on the Mixamo
preset bound to the measured Y Bot, the loop of ``bench.synthetic.bench_core`` (``core_fps_*``), after its
one warm-up frame; a checkout from before ``bench/`` existed takes them from ``core.pipeline``. Each line
gives the process's CPU ms per push or frame (``time.process_time``), the wall ms, the frames/s those
make and the 1-minute load average; the last lines the median of each version's rounds. On a shared
machine compare the CPU figures, within one run (docs/EVALUATION.md §7, docs/BENCHMARKS.md).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys

_TIMED = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
from bench.core_bench import synthetic_bodies
from kinect_retarget.coach_report import bundled_references
from kinect_retarget.core.coach import OnlineCoach, Reference
n = int(sys.argv[2])
coach = OnlineCoach(Reference.load(bundled_references()["squat"]))
bodies = synthetic_bodies(1, n, seed=5)[0]
wall, cpu = time.perf_counter(), time.process_time()
for f in range(n):
    coach.push(f / 30.0, bodies[f])
cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
with open("/proc/loadavg") as fh:
    load = float(fh.read().split()[0])
print(json.dumps({"cpu_ms": 1000.0 * cpu / n, "wall_ms": 1000.0 * wall / n, "load": load}))
"""

_TIMED_CORE = """
import json, sys, time
sys.path.insert(0, sys.argv[1])
try:
    from bench.synthetic import default_benchmark_rig, synthetic_bodies
except ImportError:  # a checkout from before bench/ kept them in core.pipeline
    from kinect_retarget.core.pipeline import default_benchmark_rig, synthetic_bodies
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings, process_many
n, performers = int(sys.argv[2]), int(sys.argv[3])
rig = default_benchmark_rig()
bodies = synthetic_bodies(performers, n)
pipes = [PerformerPipeline(rig, PipelineSettings(swaps_when_back_facing=False)) for _ in range(performers)]
process_many(pipes, 0.0, bodies[:, 0])
wall, cpu = time.perf_counter(), time.process_time()
for f in range(1, n):
    process_many(pipes, f / 30.0, bodies[:, f])
cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
with open("/proc/loadavg") as fh:
    load = float(fh.read().split()[0])
print(json.dumps({"cpu_ms": 1000.0 * cpu / (n - 1), "wall_ms": 1000.0 * wall / (n - 1), "load": load}))
"""


def timed(checkout: str, frames: int, part: str = "coach", performers: int = 1) -> dict:
    """One fresh process timing ``frames`` pushes (``part="coach"``) or frames (``"core"``) with ``checkout``'s code."""
    args = [_TIMED, checkout, str(frames)] if part == "coach" else [_TIMED_CORE, checkout, str(frames), str(performers)]
    done = subprocess.run([sys.executable, "-c", *args], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"coach_cost_ab: timing {checkout} failed:\n{done.stderr.strip()}")
    return json.loads(done.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkouts", nargs="+", metavar="checkout", help="BEFORE AFTER [more]")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=1800)
    ap.add_argument("--part", choices=("coach", "core"), default="coach")
    ap.add_argument("--performers", type=int, default=1, help="--part core: performers a frame")
    args = ap.parse_args(argv)
    cpu: dict[str, list[float]] = {c: [] for c in args.checkouts}
    for r in range(args.rounds):
        for checkout in args.checkouts:
            t = timed(checkout, args.frames, args.part, args.performers)
            cpu[checkout].append(t["cpu_ms"])
            print(f"round {r + 1} {checkout}  cpu {t['cpu_ms']:.3f} ms ({1000.0 / t['cpu_ms']:.1f}/s)  "
                  f"wall {t['wall_ms']:.3f} ms ({1000.0 / t['wall_ms']:.1f}/s)  load {t['load']:.2f}", flush=True)
    for checkout, values in cpu.items():
        m = statistics.median(values)
        print(f"median {checkout}  cpu {m:.3f} ms ({1000.0 / m:.1f}/s) over {len(values)} rounds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
