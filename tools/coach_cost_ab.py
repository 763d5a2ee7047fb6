"""The online coach's per-push cost of two versions of the code, alternating in one run (CPU and wall ms).

    .venv/bpy45/bin/python tools/coach_cost_ab.py BEFORE AFTER [--rounds 3] [--frames 1800]

BEFORE and AFTER are checkouts (``git archive <commit> | tar -x -C /tmp/before``, or ``.``). Each round
times each version in a fresh process: ``OnlineCoach.push`` with the bundled ``squat`` reference on the
deterministic moving body of ``bench.core_bench.synthetic_bodies`` at 30 fps, the same loop as
``bench.core_bench.coach_cost`` (kept here so an older checkout without its CPU figure is timed alike).
Each line gives the process's CPU ms a push (``time.process_time``), the wall ms a push and the 1-minute
load average: on a shared machine compare the CPU figures, within one run (docs/EVALUATION.md §7).
"""

from __future__ import annotations

import argparse
import json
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


def timed(checkout: str, frames: int) -> dict:
    """One fresh process timing ``frames`` pushes with ``checkout``'s code."""
    done = subprocess.run([sys.executable, "-c", _TIMED, checkout, str(frames)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"coach_cost_ab: timing {checkout} failed:\n{done.stderr.strip()}")
    return json.loads(done.stdout)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=1800)
    args = ap.parse_args(argv)
    for r in range(args.rounds):
        for name, checkout in (("before", args.before), ("after", args.after)):
            t = timed(checkout, args.frames)
            print(f"round {r + 1} {name:6s} cpu {t['cpu_ms']:.3f} ms  wall {t['wall_ms']:.3f} ms  "
                  f"load {t['load']:.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
