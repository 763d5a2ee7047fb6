"""Run every benchmark part and write ``out/bench.json`` and the ``docs/BENCHMARKS.md`` table.

bpy-free: the Blender parts run in ``python -m bench.blender_bench``
subprocesses (one per part, same interpreter), the batch part through
``kinect_retarget.batch``. ``quick`` shrinks every size so the whole run takes
well under a minute (the test uses it); the figures it gives are not meant to
be quoted.
"""

from __future__ import annotations

import compileall
import datetime
import importlib.util
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from kinect_retarget.errors import KinectRetargetError
from . import REQUIRED_KEYS
from .core_bench import classifier_cost, coach_cost, core_fps, receive_latency
from .osc_latency import osc_frame_latency
from .takes import REPO, machine_info, synthetic_take

FRAME_BUDGET_MS = 1000.0 / 30.0  # a Kinect delivers 30 frames/s: the live step must fit in one frame
PART_TIMEOUT_S = 900.0


@dataclass(frozen=True)
class Sizes:
    """How much each part measures."""

    core_frames_1: int
    core_frames_6: int
    classifier_frames: int
    recv_seconds: float
    batch_takes: int
    batch_check_alone: int


FULL = Sizes(core_frames_1=900, core_frames_6=300, classifier_frames=1800, recv_seconds=10.0,
             batch_takes=40, batch_check_alone=2)
QUICK = Sizes(core_frames_1=60, core_frames_6=20, classifier_frames=200, recv_seconds=2.0,
              batch_takes=2, batch_check_alone=1)


def compile_package() -> int:
    """Write the bytecode of ``kinect_retarget`` and ``bench`` beside their sources (``__pycache__``, which git
    and the extension build ignore); returns how many of their modules have it.

    An installed package imports from bytecode: ``pip install`` compiles it, and Python writes it at a module's
    first import. This machine sets ``PYTHONDONTWRITEBYTECODE=1``, so a checkout would compile every module again
    in every process the benchmark starts (about 0.15 s a batch worker, docs/BENCHMARKS.md). Compiled first,
    the Blender parts, batch workers and ``bake`` processes all start as an installed package does. A checkout
    that cannot be written is measured as it is (the report gives the count).
    """
    modules = [p for package in ("kinect_retarget", "bench") for p in sorted((REPO / package).rglob("*.py"))
               if "__pycache__" not in p.parts]
    for path in modules:
        compileall.compile_file(path, quiet=2)
    return sum(1 for p in modules if Path(importlib.util.cache_from_source(str(p))).is_file())


def run_blender_part(part: str, quick: bool, folder: Path) -> dict:
    """One ``blender_bench`` part in its own process; returns its JSON figures.

    ``KinectRetargetError`` with the end of its stderr when it fails.
    """
    out = folder / f"{part}.json"
    cmd = [sys.executable, "-m", "bench.blender_bench", part, "--json", str(out)]
    if quick:
        cmd.append("--quick")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (str(REPO), os.environ.get("PYTHONPATH")) if p)}
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=PART_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        raise KinectRetargetError(f"bench part {part!r} did not finish within {PART_TIMEOUT_S:.0f} s") from None
    if proc.returncode != 0 or not out.is_file():
        tail = " | ".join(proc.stderr.strip().splitlines()[-4:]) or "no message"
        raise KinectRetargetError(f"bench part {part!r} failed (exit {proc.returncode}): {tail}")
    return json.loads(out.read_text(encoding="utf-8"))


def _live_budget(f: dict) -> dict:
    """Per-frame cost of live capture with IK and the action classifier on, against the 30 fps frame."""
    per_frame, per_decision = f["classifier_ms_per_frame"], f["classifier_ms_per_decision"]
    return {"frame_budget_ms": FRAME_BUDGET_MS,
            "live_frame_ms_1": 1000.0 / f["blender_fps_1_ik"] + per_frame,
            "live_frame_ms_6": 1000.0 / f["blender_fps_6_ik"] + 6 * per_frame,
            "live_frame_ms_6_all_deciding": 1000.0 / f["blender_fps_6_ik"] + 6 * per_decision}


def _peak_memory_mb(parts: dict) -> float:
    """The largest resident set of any benchmark process: this one, the Blender parts, the bakes and readers."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0  # largest waited-for descendant
    return max([own, children] + [p.get("peak_rss_mb", 0.0) for p in parts.values()])


def run_all(out: str | os.PathLike, table: str | os.PathLike | None = None, *, quick: bool = False,
            report: Callable[[str], None] = lambda line: print(line, file=sys.stderr, flush=True)) -> dict:
    """Every part in turn; writes the JSON to ``out`` (and the Markdown to ``table``); returns the figures."""
    from .batch_bench import batch_speedup
    from .report import write_table

    sizes = QUICK if quick else FULL
    figures: dict = {}
    parts: dict[str, dict] = {}
    started = time.monotonic()
    load_before = os.getloadavg()

    def step(name: str, fn: Callable[[], dict]) -> None:
        t0 = time.monotonic()
        result = fn()
        parts[name] = result
        figures.update({k: v for k, v in result.items() if k not in ("peak_rss_mb", "bpy_version")})
        report(f"bench: {name} done in {time.monotonic() - t0:.1f} s")

    figures["bench_modules_compiled"] = compile_package()
    with tempfile.TemporaryDirectory(prefix="kr-bench-") as tmp:
        tmp = Path(tmp)
        step("core", lambda: {"core_fps_1": core_fps(1, sizes.core_frames_1),
                              "core_fps_6": core_fps(6, sizes.core_frames_6)})
        step("classifier", lambda: classifier_cost(sizes.classifier_frames))
        step("coach", lambda: coach_cost(sizes.classifier_frames))
        step("receive latency", lambda: receive_latency(
            synthetic_take(tmp / "recv.krec", 1, int(sizes.recv_seconds * 30))))
        step("osc latency", lambda: osc_frame_latency(30 if quick else 90))
        for part in ("live", "latency", "bake", "batch_profile"):
            step(part, lambda part=part: run_blender_part(part, quick, tmp))
        step("batch", lambda: batch_speedup(sizes.batch_takes, check_alone=sizes.batch_check_alone))
    figures.update(_live_budget(figures))
    figures["peak_memory_mb"] = _peak_memory_mb(parts)
    bpy_version = next((p["bpy_version"] for p in parts.values() if "bpy_version" in p), None)
    figures["machine"] = machine_info(bpy_version)
    figures["quick"] = quick
    figures["date_utc"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    figures["bench_seconds"] = time.monotonic() - started
    # other processes share the machine: the 1-minute load average before and after says how much
    figures["load_average_1min"] = {"before": round(load_before[0], 2), "after": round(os.getloadavg()[0], 2)}
    missing = [k for k in REQUIRED_KEYS if not _is_finite(figures.get(k))]
    if missing:
        raise KinectRetargetError(f"bench: no finite figure for {', '.join(missing)}")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(figures, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    report(f"bench: wrote {out}")
    if table is not None:
        write_table(table, figures)
        report(f"bench: wrote {table}")
    return figures


def _is_finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
