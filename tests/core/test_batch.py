"""Batch baking: a real process pool of headless Blenders, resumption, interruption, a Dask cluster."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kinect_retarget.batch import BakeOptions, run_batch
from kinect_retarget.io import read_take
from kinect_retarget.io.krec import write_krec
from kinect_retarget.core.skeleton import Take
from tests.conftest import REPO, SAMPLES

pytest.importorskip("bpy")  # every take is baked by a headless Blender
RIG = REPO / "test_blend" / "mixamo.blend"


@pytest.fixture(scope="module")
def takes(tmp_path_factory) -> Path:
    """Four short real takes and one malformed file, in a folder of their own."""
    folder = tmp_path_factory.mktemp("takes")
    sources = [SAMPLES / "labanotation" / "Ges01_wavehand.csv", SAMPLES / "labanotation" / "Ges04_comehere.csv",
               SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt",
               SAMPLES / "keraal" / "G3-Kinect-ELK-P1T1-Unknown-C-0.txt"]
    for k, src in enumerate(sources):
        take = read_take(src)
        write_krec(folder / f"take{k}.krec", Take(take.header, take.frames[:45]))
    (folder / "broken.krec").write_text('{"format":"krec","version":1,"joint_set":"kinect_v2"}\n{"t": "soon"}\n')
    return folder


def _options(**kw) -> BakeOptions:
    return BakeOptions(rig=str(RIG), **kw)


def _bake_alone(take: Path, out: Path) -> Path:
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "bake", str(take), "--rig", str(RIG),
                           "--out", str(out / "alone.blend"), "--dump", str(out / "alone.npz")],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    return out / "alone.npz"


def test_pool_bakes_every_take_and_reports_the_broken_one(takes, tmp_path):
    import shutil

    takes = Path(shutil.copytree(takes, tmp_path / "takes"))  # this test edits a take: work on a copy
    out = tmp_path / "out"
    results = run_batch(str(takes / "*.krec"), out, _options(), jobs=2, progress=False)
    by_name = {r["name"]: r for r in results}
    assert {by_name[f"take{k}"]["status"] for k in range(4)} == {"ok"}
    assert by_name["broken"]["status"] == "failed" and "broken.krec" in by_name["broken"]["error"]
    for k in range(4):
        assert (out / f"take{k}" / f"take{k}.blend").is_file() and (out / f"take{k}" / f"take{k}.npz").is_file()
        assert by_name[f"take{k}"]["frames"] == 45
    assert not (out / "broken").exists() and not list(out.glob(".tmp-*"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"ok": 4, "failed": 1}
    assert (out / "summary.csv").read_text().splitlines()[0] == "take,frames,seconds,status,error"
    # The same outputs as the bake command run by itself.
    alone = np.load(_bake_alone(takes / "take2.krec", tmp_path))
    batched = np.load(out / "take2" / "take2.npz")
    for key in ("heads", "tails", "yaw_deg", "input_joints", "input_states", "time"):
        assert np.array_equal(alone[key], batched[key], equal_nan=True), key
    # Run again: nothing is baked twice; a changed take is.
    again = run_batch(str(takes / "*.krec"), out, _options(), jobs=2, progress=False)
    assert {r["name"]: r["status"] for r in again if r["name"] != "broken"} == {f"take{k}": "skipped" for k in range(4)}
    take0 = read_take(takes / "take0.krec")
    write_krec(takes / "take0.krec", Take(take0.header, take0.frames[:40]))
    third = {r["name"]: r for r in run_batch(str(takes / "*.krec"), out, _options(), jobs=2, progress=False)}
    assert third["take0"]["status"] == "ok" and third["take0"]["frames"] == 40
    assert third["take1"]["status"] == "skipped"


def test_killed_batch_finishes_only_the_remaining_takes(takes, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "kinect_retarget", "batch", str(takes / "take*.krec"), "--rig", str(RIG),
           "--out", str(out), "--jobs", "1", "--no-progress", "--no-ik"]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not any((out / f"take{k}" / ".batch.json").is_file() for k in range(4)):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    done = sorted(p.parent.name for p in out.glob("take*/.batch.json"))
    assert 1 <= len(done) < 4
    time.sleep(1.0)  # the killed batch's Blender is told to stop too (parent-death signal)
    second = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=900)
    assert second.returncode == 0, second.stderr
    summary = {r["name"]: r["status"] for r in json.loads((out / "summary.json").read_text())["takes"]}
    assert all(summary[n] == "skipped" for n in done)
    assert sorted(n for n, s in summary.items() if s == "ok") == sorted(set(summary) - set(done))
    assert not list(out.glob(".tmp-*"))


def test_dask_local_cluster_runs_the_batch(takes, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "out"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        results = run_batch(str(takes / "*.krec"), out, _options(no_ik=True), scheduler=cluster.scheduler_address,
                            progress=False)
    by_name = {r["name"]: r for r in results}
    assert by_name["broken"]["status"] == "failed" and by_name["broken"]["error"]
    for k in range(4):
        assert by_name[f"take{k}"]["status"] == "ok"
        d = np.load(out / f"take{k}" / f"take{k}.npz")
        assert d["heads"].shape[:2] == (1, 45) and np.isfinite(d["heads"]).any()
    assert json.loads((out / "summary.json").read_text())["counts"] == {"ok": 4, "failed": 1}


def test_bad_batch_usage_exits_2(tmp_path):
    run = lambda *a: subprocess.run([sys.executable, "-m", "kinect_retarget", "batch", *a], cwd=REPO,
                                    capture_output=True, text=True, timeout=120)
    r = run(str(tmp_path / "*.krec"), "--rig", str(RIG), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "no takes match" in r.stderr
    r = run(str(tmp_path / "*.krec"), "--rig", str(tmp_path / "nope.blend"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "rig file" in r.stderr
