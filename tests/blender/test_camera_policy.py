"""One camera policy: the sidebar bake and the ``bake`` command place a take without a floor plane identically."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.rig.pose import evaluated_heads_tails  # noqa: E402
from kinect_retarget.blender.takes import bake as takebake  # noqa: E402
from kinect_retarget.core import coords  # noqa: E402
from kinect_retarget.io.bvh import simulate_bvh  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from tests.conftest import REPO, SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

CMU = SAMPLES / "bvh" / "CMU_13_29.bvh"


def _sidebar_heads(rig_path, krec, monkeypatch=None) -> tuple[np.ndarray, list[str], np.ndarray]:
    """Bake ``krec`` onto the rig the way the sidebar's Bake button does; every bone's head per scene frame."""
    bpy.ops.wm.open_mainfile(filepath=str(rig_path))
    obj = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base, scene.frame_start = 30, 1.0, 1
    takebake.bake_take(scene, krec, [SlotConfig(obj.name, use_ik=False)])
    frames = np.arange(1, 61)
    heads = []
    for f in frames:
        scene.frame_set(int(f))
        h, _t, names = evaluated_heads_tails(obj)
        heads.append(h)
    return frames, names, np.stack(heads)


def test_sidebar_bake_and_bake_command_place_a_take_without_floor_identically(tmp_path, monkeypatch):
    # A sensor 1.4 m up, tilted 15° down; the take then forgets where its floor was (as a CSV take does).
    take, _truth = simulate_bvh(CMU, camera_height=1.4, camera_tilt_deg=15.0, seed=2)
    take.header.floor, take.header.sensor = None, None
    take.frames = take.frames[750:900]  # the stretch where the performer walks toward the sensor
    krec = tmp_path / "ges01.krec"
    write_krec(krec, take)
    rig = make_fixtures.save_fixture("mixamo", tmp_path)
    dump = tmp_path / "cli.npz"
    proc = subprocess.run([sys.executable, "-m", "kinect_retarget", "bake", str(krec), "--rig", str(rig),
                           "--out", str(tmp_path / "cli.blend"), "--dump", str(dump), "--no-ik"],
                          cwd=REPO, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    d = np.load(dump)
    cli_names = [str(n) for n in d["bone_names"]]
    t = d["time"] - d["time"][0]

    frames, names, heads = _sidebar_heads(rig, krec)
    order = [names.index(n) for n in cli_names]
    shown = (frames - 1) / 30.0  # scene frame k shows take time (k − 1) / fps
    cli = np.stack([np.stack([np.interp(shown, t, d["heads"][0, :, b, c]) for c in range(3)], -1)
                    for b in range(len(cli_names))], axis=1)
    side = heads[:, order]
    # Both run the one policy: the camera pose estimated from the feet (coords.camera_pose_for).
    err = np.linalg.norm(side - cli, axis=-1)
    assert float(np.nanmax(err)) < 0.005, float(np.nanmax(err))

    # The check can fail: with the sidebar's former policy (a level sensor at 0.8 m when the take has
    # no floor) the same bake leans by the sensor's tilt.
    monkeypatch.setattr(takebake, "take_camera_pose", lambda take: coords.default_pose())
    _, _, old = _sidebar_heads(rig, krec)
    assert float(np.nanmax(np.linalg.norm(old[:, order] - cli, axis=-1))) > 0.05
