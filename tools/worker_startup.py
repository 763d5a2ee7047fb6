"""What a batch worker costs before its takes run alike: its start-up and its first take, and the IK set-up's
pole-angle search alone. Both print one JSON line; run each on two checkouts, alternated, to compare them.

    .venv/bpy45/bin/python tools/worker_startup.py worker CHECKOUT   # a worker of CHECKOUT bakes 4 takes
    .venv/bpy45/bin/python tools/worker_startup.py pole CHECKOUT     # IKRig.setup, search included, 8 times

``worker`` spawns ``python -m kinect_retarget.batch_worker --rig test_blend/mixamo.blend`` in CHECKOUT and
times its ready line and each take's done line (wall seconds), and reads the worker's CPU seconds from
``/proc`` at each (Linux; the tick is 0.01 s). The takes are the bench's simulated 75-frame takes. An
installed package runs from compiled bytecode; to time that on a machine with ``PYTHONDONTWRITEBYTECODE``
set, run ``python -m compileall -q kinect_retarget`` in a *copy* of the checkout and time the copy.
``pole`` runs in this process, on CHECKOUT's code: the CPU seconds of ``IKRig.setup`` on ``mixamo.blend``
with the search's cache cleared, the first and the median of the other seven.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict
from pathlib import Path

TAKES = 4


def _cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (``/proc/PID/stat`` fields 14 and 15)."""
    with open(f"/proc/{pid}/stat") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def worker(checkout: Path) -> dict:
    sys.path.insert(0, str(checkout))  # the imports below are CHECKOUT's code, so they come after this
    from bench.batch_bench import simulated_takes
    from kinect_retarget.batch import BakeOptions

    rig = checkout / "test_blend" / "mixamo.blend"
    options = asdict(BakeOptions(rig=str(rig)))
    with tempfile.TemporaryDirectory(prefix="kr-startup-") as tmp:
        takes = simulated_takes(Path(tmp) / "takes", TAKES)
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, "-m", "kinect_retarget.batch_worker", "--rig", str(rig)],
                                cwd=checkout, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.DEVNULL, text=True)
        ready = json.loads(proc.stdout.readline())
        if ready["event"] != "ready":
            raise RuntimeError(f"the worker did not start: {ready}")
        wall, cpu = [time.perf_counter() - start], [_cpu_seconds(proc.pid)]
        for i, take in enumerate(takes):
            out = Path(tmp) / "out" / take.stem
            out.mkdir(parents=True)
            proc.stdin.write(json.dumps({"id": i, "take": str(take), "out_dir": str(out), "name": take.stem,
                                         "options": options}) + "\n")
            proc.stdin.flush()
            while (answer := json.loads(proc.stdout.readline()))["event"] != "done":
                pass
            if not answer["ok"]:
                raise RuntimeError(f"take {take.name} failed: {answer['error']}")
            wall.append(time.perf_counter() - start)
            cpu.append(_cpu_seconds(proc.pid))
        proc.stdin.close()
        proc.wait()
    takes_s = [b - a for a, b in zip(wall, wall[1:])]
    return {"checkout": str(checkout), "ready_s": round(wall[0], 3), "takes_s": [round(t, 3) for t in takes_s],
            "first_extra_s": round(takes_s[0] - statistics.median(takes_s[1:]), 3),
            "ready_cpu_s": round(cpu[0], 2), "takes_cpu_s": [round(b - a, 2) for a, b in zip(cpu, cpu[1:])]}


def pole(checkout: Path, runs: int = 8) -> dict:
    sys.path.insert(0, str(checkout))  # the imports below are CHECKOUT's code, so they come after this
    import bpy

    from kinect_retarget.blender.rig import ik as IK
    from kinect_retarget.blender.rig.rest import rest_data
    from kinect_retarget.blender.takes import headless

    bpy.ops.wm.open_mainfile(filepath=str(checkout / "test_blend" / "mixamo.blend"), load_ui=False)
    obj = headless.pick_armature(None)
    rig = headless.bound_rig(rest_data(obj))[0]
    cpu = []
    for _ in range(runs):
        IK._POLE_ANGLES.clear()
        ikr = IK.IKRig(obj, rig)
        c = time.process_time()
        ikr.setup()
        cpu.append(time.process_time() - c)
        IK.remove_ik(obj)
    return {"checkout": str(checkout), "setup_cpu_s_first": round(cpu[0], 4),
            "setup_cpu_s_median": round(statistics.median(cpu[1:]), 4)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("worker", "pole"))
    parser.add_argument("checkout", type=Path)
    args = parser.parse_args(argv)
    checkout = args.checkout.resolve()
    print(json.dumps(worker(checkout) if args.what == "worker" else pole(checkout)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
