"""The documented Dask cluster, started as a user starts one: separate ``dask scheduler`` and ``dask worker``
programs, the package pip-installed into a fresh virtual environment (not imported from the checkout), run
from a folder outside the checkout; the batch gives the outputs of the local pool."""

from __future__ import annotations

import json
import os
import shutil
import site
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from kinect_retarget.batch import BakeOptions, run_batch
from kinect_retarget.core.skeleton import Take
from kinect_retarget.io import read_take
from kinect_retarget.io.krec import write_krec
from tests.conftest import REPO, SAMPLES

pytest.importorskip("bpy")
distributed = pytest.importorskip("distributed")
RIG = REPO / "test_blend" / "mixamo.blend"
SOURCES = ("pyproject.toml", "setup.py", "README.md", "LICENSE", "kinect_retarget")


def _clean_env() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
    return env


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def venv(tmp_path_factory) -> Path:
    """A new venv that sees this interpreter's site-packages (bpy, numpy, dask) but not the checkout, with
    ``pip install --no-deps`` of a copy of the project (the build leaves nothing in the checkout)."""
    top = tmp_path_factory.mktemp("cluster")
    src = top / "src"
    src.mkdir()
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(p, src / name)
    env_dir = top / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(env_dir)], check=True, cwd=top, env=_clean_env(), timeout=300)
    python = env_dir / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True, cwd=top).stdout.strip()
    # Only site-packages folders: a venv inside the checkout (.venv/) is fine, the checkout itself is not on the path.
    ours = [p for p in site.getsitepackages() if Path(p).is_dir() and Path(p).resolve() != REPO]
    (Path(purelib) / "bpy_site.pth").write_text("\n".join(str(Path(p).resolve()) for p in ours) + "\n")
    proc = subprocess.run([str(python), "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", str(src)],
                          capture_output=True, text=True, cwd=top, env=_clean_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    where = subprocess.run([str(python), "-c", "import kinect_retarget; print(kinect_retarget.__file__)"],
                           capture_output=True, text=True, check=True, cwd=top, env=_clean_env()).stdout.strip()
    assert Path(where).is_relative_to(env_dir) and not Path(where).is_relative_to(REPO)
    # The guide's worker line is `pip install "…/kinect_retarget[blender,dask]"`: the installed package offers
    # those extras (installed here with --no-deps: this machine has no index; the venv sees bpy and Dask).
    extras = subprocess.run([str(python), "-c", "import importlib.metadata as m; "
                             "print(chr(10).join(m.requires('kinect-retarget') or []))"],
                            capture_output=True, text=True, check=True, cwd=top, env=_clean_env()).stdout
    assert any(r.startswith("bpy") and 'extra == "blender"' in r for r in extras.splitlines()), extras
    assert any(r.startswith("distributed") and 'extra == "dask"' in r for r in extras.splitlines()), extras
    return env_dir


@pytest.fixture(scope="module")
def takes(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("cluster_takes")
    for k, src in enumerate([SAMPLES / "labanotation" / "Ges01_wavehand.csv",
                             SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt",
                             SAMPLES / "labanotation" / "Ges04_comehere.csv"]):
        take = read_take(src)
        write_krec(folder / f"take{k}.krec", Take(take.header, take.frames[:30 + 10 * k]))
    (folder / "two_bodies.csv").write_bytes((SAMPLES / "generic" / "two_bodies.csv").read_bytes())
    (folder / "manifest.json").write_text(json.dumps([{"file": p.name} for p in sorted(folder.glob("*.*"))
                                                      if p.suffix != ".json"]))
    return folder


def test_a_plain_scheduler_and_two_installed_workers_run_the_batch(venv, takes, tmp_path):
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    env = _clean_env()
    # The scheduler's Python has no kinect_retarget at all.
    assert subprocess.run([sys.executable, "-c", "import kinect_retarget"], cwd=outside, env=env,
                          capture_output=True).returncode != 0
    port, dash = _free_port(), _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask_cmd = Path(sys.executable).parent / "dask"
    scheduler_cmd = [str(dask_cmd)] if dask_cmd.is_file() else [sys.executable, "-m", "dask"]
    procs = [subprocess.Popen(scheduler_cmd + ["scheduler", "--host", "127.0.0.1", "--port", str(port),
                                               "--dashboard-address", f"127.0.0.1:{dash}"],
                              cwd=outside, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)]
    try:
        deadline = time.monotonic() + 120
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                assert time.monotonic() < deadline and procs[0].poll() is None, "the scheduler did not start"
                time.sleep(0.5)
        for k in range(2):  # `dask worker ADDRESS --nthreads 1` of the workers' venv (Dask is in the site it sees)
            procs.append(subprocess.Popen([str(venv / "bin" / "python"), "-m", "dask", "worker", address,
                                           "--nthreads", "1", "--no-dashboard", "--name", f"w{k}"],
                                          cwd=outside, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with distributed.Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=180)
        out = tmp_path / "dask_out"
        run = subprocess.run([str(venv / "bin" / "kinect-retarget"), "batch", str(takes / "manifest.json"),
                              "--rig", str(RIG), "--out", str(out), "--scheduler", address],
                             cwd=outside, env=env, capture_output=True, text=True, timeout=900)
        assert run.returncode == 0, run.stderr[-3000:]
        assert f"dashboard http://127.0.0.1:{dash}/status" in run.stderr
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=60)
            except subprocess.TimeoutExpired:
                p.kill()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["counts"] == {"ok": 4}, summary["takes"]
    assert summary["run"]["dashboard"].startswith(f"http://127.0.0.1:{dash}")
    # One persistent Blender per Dask worker, each baking several takes.
    assert 1 <= summary["run"]["workers"] <= 2
    local = run_batch(str(takes / "manifest.json"), tmp_path / "local_out", BakeOptions(rig=str(RIG)), jobs=2,
                      progress=False)
    assert {r["status"] for r in local} == {"ok"}
    for r in local:
        a, b = out / r["name"] / f"{r['name']}.npz", tmp_path / "local_out" / r["name"] / f"{r['name']}.npz"
        with np.load(a, allow_pickle=False) as x, np.load(b, allow_pickle=False) as y:
            assert sorted(x.files) == sorted(y.files)
            for key in x.files:
                assert np.array_equal(x[key], y[key], equal_nan=x[key].dtype.kind in "fc"), (r["name"], key)
