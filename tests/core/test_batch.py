"""Batch baking: persistent headless Blenders and one process per take, resumption, interruption, faults,
manifest roots, one run per output folder, a Dask cluster."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, replace
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kinect_retarget import batch as batch_mod
from kinect_retarget.batch import (BakeOptions, BatchJob, Limits, OutputLock, _spawn, collect_takes, dask_bake,
                                   run_batch)
from kinect_retarget.io import read_take
from kinect_retarget.io.krec import write_krec
from kinect_retarget.core.skeleton import J, KINECT_V1, Body, Frame, Take
from kinect_retarget.errors import ConfigError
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


def test_pool_bakes_every_take_and_reports_the_broken_one(takes, tmp_path):
    import shutil

    takes = Path(shutil.copytree(takes, tmp_path / "takes"))  # this test edits a take: work on a copy
    out = tmp_path / "out"
    # FK keys only: this is about the pool; the outputs against single bakes, IK on, are the next tests'.
    results = run_batch(str(takes / "*.krec"), out, _options(no_ik=True), jobs=2, progress=False)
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
    # Run again: nothing is baked twice; a changed take is.
    again = run_batch(str(takes / "*.krec"), out, _options(no_ik=True), jobs=2, progress=False)
    assert {r["name"]: r["status"] for r in again if r["name"] != "broken"} == {f"take{k}": "skipped" for k in range(4)}
    take0 = read_take(takes / "take0.krec")
    write_krec(takes / "take0.krec", Take(take0.header, take0.frames[:40]))
    third = {r["name"]: r for r in run_batch(str(takes / "*.krec"), out, _options(no_ik=True), jobs=2,
                                             progress=False)}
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


def _arrays_equal(a: Path, b: Path) -> list[str]:
    """The keys whose arrays differ between two dumps (NaN equal to NaN); [] when every array is equal."""
    with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
        assert sorted(x.files) == sorted(y.files)
        return [k for k in x.files if x[k].shape != y[k].shape or x[k].dtype != y[k].dtype
                or not np.array_equal(x[k], y[k], equal_nan=x[k].dtype.kind in "fc")]


@pytest.fixture(scope="module")
def mixed_takes(tmp_path_factory) -> Path:
    """Takes that differ in performer count (2 vs 1), joint set (Kinect v2, Kinect v1), source format and length."""
    folder = tmp_path_factory.mktemp("mixed")
    (folder / "two_bodies.csv").write_bytes((SAMPLES / "generic" / "two_bodies.csv").read_bytes())
    laban = read_take(SAMPLES / "labanotation" / "Ges04_comehere.csv")
    write_krec(folder / "laban.krec", Take(laban.header, laban.frames[:60]))
    keraal = read_take(SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt")
    write_krec(folder / "keraal.krec", Take(keraal.header, keraal.frames[:23]))
    # The same motion as a Kinect v1 reports it: its 20 joints, three of them under other names.
    v1_from_v2 = {"HipCenter": "SpineBase", "Spine": "SpineMid", "ShoulderCenter": "SpineShoulder"}
    pick = [J[v1_from_v2.get(n, n)] for n in KINECT_V1.joints]
    frames = [Frame(t=f.t, seq=f.seq, bodies=[Body(id=b.id, positions=b.positions[pick].copy(),
                                                   states=b.states[pick].copy()) for b in f.bodies])
              for f in keraal.frames[30:64]]
    write_krec(folder / "kinect1.krec", Take(replace(keraal.header, joint_set="kinect_v1"), frames))
    assert read_take(folder / "kinect1.krec").header.joint_set == "kinect_v1"
    return folder


def test_persistent_worker_gives_the_outputs_of_single_bakes_in_any_order(mixed_takes, tmp_path):
    names = ["two_bodies", "laban", "keraal", "kinect1"]
    files = {"two_bodies": "two_bodies.csv", "laban": "laban.krec", "keraal": "keraal.krec", "kinect1": "kinect1.krec"}
    forward, backward = tmp_path / "forward.txt", tmp_path / "backward.txt"
    forward.write_text("\n".join(str(mixed_takes / files[n]) for n in names))
    backward.write_text("\n".join(str(mixed_takes / files[n]) for n in reversed(names)))
    opts = _options(bvh=True)
    alone_bakes = {}  # every take baked by a `bake` command of its own, running beside the batches
    for n in names:
        alone = tmp_path / "alone" / n
        alone.mkdir(parents=True)
        alone_bakes[n] = subprocess.Popen(
            [sys.executable, "-m", "kinect_retarget", "bake", str(mixed_takes / files[n]), "--rig", str(RIG),
             "--out", str(alone / f"{n}.blend"), "--dump", str(alone / f"{n}.npz"), "--bvh", str(alone / f"{n}.bvh")],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=open(alone / "stderr.txt", "w"))
    runs = {}
    for label, manifest, kw in (("forward", forward, {"jobs": 1}), ("backward", backward, {"jobs": 1}),
                                ("process", forward, {"jobs": 2, "persistent": False})):
        results = run_batch(str(manifest), tmp_path / label, opts, progress=False, root=mixed_takes, **kw)
        assert {r["status"] for r in results} == {"ok"}, results
        runs[label] = results
    # One loaded Blender baked every take of a persistent run, in the manifest's order.
    for label in ("forward", "backward"):
        assert len({r["worker"] for r in runs[label]}) == 1
    assert len({r["worker"] for r in runs["process"]}) == 4
    for n in names:
        alone = tmp_path / "alone" / n
        assert alone_bakes[n].wait(timeout=600) == 0, (alone / "stderr.txt").read_text()
        bvhs = sorted(p.name for p in alone.glob("*.bvh"))
        assert len(bvhs) == (2 if n == "two_bodies" else 1)
        for label in runs:
            out = tmp_path / label / n
            assert _arrays_equal(alone / f"{n}.npz", out / f"{n}.npz") == [], (label, n)
            assert sorted(p.name for p in out.glob("*.bvh")) == bvhs
            for b in bvhs:
                assert (out / b).read_text() == (alone / b).read_text(), (label, b)
    with np.load(tmp_path / "forward" / "two_bodies" / "two_bodies.npz") as d:
        assert d["heads"].shape[0] == 2  # the second performer is there, on its own rig copy


def test_a_crashing_and_a_hanging_take_fail_alone(takes, tmp_path, monkeypatch):
    monkeypatch.setenv("KINECT_RETARGET_BATCH_FAULTS", "crash:take1,hang:take2")
    out = tmp_path / "out"
    limits = Limits(timeout=20.0, timeout_per_frame=0.0)
    results = run_batch(str(takes / "take*.krec"), out, _options(no_ik=True), jobs=1, progress=False, limits=limits)
    by_name = {r["name"]: r for r in results}
    assert by_name["take0"]["status"] == by_name["take3"]["status"] == "ok"
    assert by_name["take1"]["status"] == "failed" and "SIGSEGV" in by_name["take1"]["error"]
    assert by_name["take2"]["status"] == "failed" and "timed out" in by_name["take2"]["error"]
    # A fresh Blender after each lost one; the outputs of the good takes are complete and stamped.
    assert len({by_name[n]["worker"] for n in ("take0", "take2", "take3")}) == 3
    for n in ("take0", "take3"):
        assert (out / n / ".batch.json").is_file() and (out / n / f"{n}.npz").is_file()
    assert not (out / "take1").exists() and not (out / "take2").exists() and not list(out.glob(".tmp-*"))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"ok": 2, "failed": 2} and summary["run"]["failed"] == 2
    # Run again without the faults: only the two failed takes are baked.
    monkeypatch.delenv("KINECT_RETARGET_BATCH_FAULTS")
    again = {r["name"]: r["status"] for r in run_batch(str(takes / "take*.krec"), out, _options(no_ik=True),
                                                        jobs=1, progress=False)}
    assert again == {"take0": "skipped", "take1": "ok", "take2": "ok", "take3": "skipped"}


def test_every_blender_a_batch_starts_runs_one_blas_thread_unless_the_user_chose(monkeypatch):
    probe = "import os; print(os.environ['OPENBLAS_NUM_THREADS'], os.environ['MKL_NUM_THREADS'])"
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    proc = _spawn([sys.executable, "-c", probe], stdout=subprocess.PIPE)
    assert proc.communicate(timeout=60)[0].split() == ["1", "1"]
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "2")  # what the user set stays
    proc = _spawn([sys.executable, "-c", probe], stdout=subprocess.PIPE)
    assert proc.communicate(timeout=60)[0].split() == ["2", "1"]


def test_workers_launched_before_planning_never_outlive_the_batch(takes, tmp_path, monkeypatch):
    started = []

    def spawn(cmd, **kw):
        proc = _spawn(cmd, **kw)
        started.append(proc)
        return proc

    monkeypatch.setattr(batch_mod, "_spawn", spawn)
    # The workers start before the takes are planned: a plan that fails kills them.
    with pytest.raises(ConfigError, match="no takes match"):
        run_batch(str(takes / "none*.krec"), tmp_path / "out", _options(no_ik=True), jobs=2, progress=False)
    assert len(started) == 2 and all(p.poll() is not None for p in started)
    # One take to bake on two launched workers: the spare one is stopped, the other bakes it.
    first = run_batch(str(takes / "take0.krec"), tmp_path / "out", _options(no_ik=True), jobs=2, progress=False)
    assert [r["status"] for r in first] == ["ok"] and first[0]["worker"] in [p.pid for p in started[2:]]
    # Nothing left to bake: both are stopped without a take.
    again = run_batch(str(takes / "take0.krec"), tmp_path / "out", _options(no_ik=True), jobs=2, progress=False)
    assert [r["status"] for r in again] == ["skipped"]
    assert len(started) == 6 and all(p.poll() is not None for p in started)


def test_a_worker_that_baked_leaves_no_files_behind(takes, tmp_path, monkeypatch):
    scratch = tmp_path / "scratch"  # the temporary folder of the workers (Python's and Blender's)
    scratch.mkdir()
    monkeypatch.setenv("TMPDIR", str(scratch))
    results = run_batch(str(takes / "take*.krec"), tmp_path / "out", _options(no_ik=True), jobs=1, progress=False,
                        limits=Limits(recycle_after=2))
    assert [r["status"] for r in results] == ["ok"] * 4 and len({r["worker"] for r in results}) == 2
    # Each worker ends without Blender's own exit: it removed its pristine rig and Blender's session folder.
    assert list(scratch.iterdir()) == []


def test_take_blend_files_are_compressed_as_the_rig_file_unless_asked_not_to(takes, tmp_path):
    assert RIG.read_bytes()[:4] == b"\x28\xb5\x2f\xfd"  # the bundled rig is saved compressed (zstd)
    for label, opts in (("as_rig", _options(no_ik=True)), ("plain", _options(no_ik=True, no_compress=True))):
        results = run_batch(str(takes / "take0.krec"), tmp_path / label, opts, jobs=1, progress=False)
        assert [r["status"] for r in results] == ["ok"]
    # The worker reopens an uncompressed copy of the rig between takes; what it saves follows the rig file.
    assert (tmp_path / "as_rig" / "take0" / "take0.blend").read_bytes()[:4] == b"\x28\xb5\x2f\xfd"
    assert (tmp_path / "plain" / "take0" / "take0.blend").read_bytes()[:7] == b"BLENDER"
    assert _arrays_equal(tmp_path / "as_rig" / "take0" / "take0.npz", tmp_path / "plain" / "take0" / "take0.npz") == []


def test_a_worker_is_recycled_after_n_takes(takes, tmp_path):
    results = run_batch(str(takes / "take*.krec"), tmp_path / "out", _options(no_ik=True), jobs=1, progress=False,
                        limits=Limits(recycle_after=2))
    pids = [r["worker"] for r in sorted(results, key=lambda r: r["name"])]
    assert pids[0] == pids[1] != pids[2] == pids[3]
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())["run"]
    assert summary["workers"] == 2 and summary["worker_peak_rss_mb"] > 50
    assert summary["done"] == summary["total"] == 4 and summary["takes_per_second"] > 0


def test_progress_shows_rate_time_left_and_failures(takes, tmp_path):
    import io

    stream = io.StringIO()
    run_batch(str(takes / "*.krec"), tmp_path / "out", _options(no_ik=True), jobs=1, stream=stream)
    lines = stream.getvalue().splitlines()
    assert lines[-1].startswith("[##############################] 5/5") and "takes/s" in lines[-1]
    assert "0:00 left" in lines[-1] and "1 failed" in lines[-1]
    assert any("broken" in ln and "failed" in ln for ln in lines)  # a failure is shown when it happens


def test_manifest_paths_outside_the_root_are_refused(takes, tmp_path):
    folder = tmp_path / "manifests"
    folder.mkdir()
    (folder / "evil.json").write_text(json.dumps([{"file": "../../../../etc/passwd"}]))
    r = subprocess.run([sys.executable, "-m", "kinect_retarget", "batch", str(folder / "evil.json"), "--rig", str(RIG),
                        "--out", str(tmp_path / "out")], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "outside" in r.stderr and "--root" in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "out" / "passwd").exists()
    (folder / "list.txt").write_text(str(takes / "take0.krec") + "\n")
    with pytest.raises(ConfigError, match="outside"):
        collect_takes(str(folder / "list.txt"))
    assert collect_takes(str(folder / "list.txt"), root=takes) == [takes / "take0.krec"]
    # The committed sample manifest names ../labanotation/…: its root is samples/.
    with pytest.raises(ConfigError, match="outside"):
        collect_takes(str(SAMPLES / "actions" / "manifest.json"))
    assert len(collect_takes(str(SAMPLES / "actions" / "manifest.json"), root=SAMPLES)) > 5
    # A Dask worker checks the job again before it opens anything.
    job = BatchJob(take="/etc/passwd", name="passwd", out_root=str(tmp_path / "out"), options={"rig": str(RIG)},
                   fingerprint="x", root=str(takes))
    with pytest.raises(ConfigError, match="outside"):
        dask_bake(asdict(job))


def test_a_second_run_leaves_a_live_runs_temporaries_alone(takes, tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    cmd = [sys.executable, "-m", "kinect_retarget", "batch", str(takes / "take0.krec"), "--rig", str(RIG),
           "--out", str(out), "--no-ik", "--no-progress"]
    with OutputLock(out):  # a live run holds the folder and has work in progress
        work = out / ".tmp-livebatch-take0-0001"
        work.mkdir()
        (work / "take0.npz").write_bytes(b"half written")
        r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and "in use by another batch run" in r.stderr and f"pid {os.getpid()}" in r.stderr
        assert (work / "take0.npz").read_bytes() == b"half written"
    # That run is gone: the next one takes the folder over and drops what the dead run left.
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert not work.exists() and (out / "take0" / ".batch.json").is_file()
