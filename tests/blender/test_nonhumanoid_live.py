"""Direct mapping onto the non-humanoid fixtures (deer, butterfly, plant) moves them live and bakes an Action."""

from __future__ import annotations

import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig import anim  # noqa: E402
from kinect_retarget.blender.takes import bake as takebake  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from kinect_retarget.blender.capture.extensions import live_session  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

make_fixtures = pytest.importorskip("test_blend.make_fixtures")

BALANCING = SAMPLES / "labanotation" / "Ges02_balancinghands.csv"  # both arms and the trunk move


def _quats(obj) -> np.ndarray:
    buf = np.empty(4 * len(obj.pose.bones))
    obj.pose.bones.foreach_get("rotation_quaternion", buf)
    return buf.reshape(-1, 4)


@pytest.mark.parametrize("fixture", ["deer", "butterfly", "plant"])
def test_non_humanoid_slot_moves_live_and_bakes(fixture, tmp_path):
    rig = make_fixtures.make_fixture(fixture, with_mesh=False)
    take = tmp_path / "balancing.krec"
    write_krec(take, read_take(BALANCING))
    rest = _quats(rig).copy()
    session = live_session([SlotConfig(rig.name, preset=fixture)],
                             reader_args=["--source", "replay", "--input", str(take), "--speed", "3"])
    session.start()
    try:
        moved = 0.0
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and session.stats.frames_received < 100:
            session.tick()
            moved = max(moved, float(np.abs(_quats(rig) - rest).max()))
            time.sleep(1 / 60)
        assert session.stats.frames_received >= 100
        assert moved > 0.02, f"{fixture} did not move live"
    finally:
        session.stop()
    actions = takebake.bake_take(bpy.context.scene, take, [SlotConfig(rig.name, preset=fixture)])
    action = actions[rig.name]
    curves = anim.fcurves(action, anim.slot_for(action, rig))
    assert len(curves) >= 8
    frames = anim.keyed_frames(action, anim.slot_for(action, rig))
    assert len(frames) > 100
