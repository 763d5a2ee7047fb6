"""Live capture on a glTF-imported character keeps the root bounds ``bake`` keeps (docs/EVALUATION.md,
"Root motion on real rigs"): the real reader subprocess replays a real KERAAL take, ``CaptureSession.tick()``
poses the rig, and every posed frame is scored by ``core.rootbounds`` as the evaluation scores a bake."""

from __future__ import annotations

import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.rig.pose import evaluated_heads_tails  # noqa: E402
from kinect_retarget.blender.rig.rest import rest_data  # noqa: E402
from kinect_retarget.blender.capture.session import CaptureSession  # noqa: E402
from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.cli.eval_root import score_bake  # noqa: E402
from kinect_retarget.core.rootbounds import RigFrame, check_root  # noqa: E402
from kinect_retarget.core.skeleton import J  # noqa: E402
from kinect_retarget.io import read_take  # noqa: E402
from kinect_retarget.io.krec import write_krec  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402

variants = pytest.importorskip("test_blend.variants")

TAKE = SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"


def _live(rig_path, krec, *, use_ik: bool, posed: int = 40, timeout: float = 120.0):
    """Drive the rig live (the take looping) until ``posed`` ticks posed a new frame: ``(heads (N, B, 3), input
    pelvis (N, 3), σ, rig frame)`` of those ticks, bone order of ``rest_data``."""
    bpy.ops.wm.open_mainfile(filepath=str(rig_path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    rest = rest_data(obj)
    session = CaptureSession([SlotConfig(obj.name, use_ik=use_ik)],
                             reader_args=["--source", "replay", "--input", str(krec), "--loop"])
    heads, pelvis = [], []
    session.start()
    try:
        perf = session.performers[0]
        driver = perf.driver
        seen = 0
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(heads) < posed:
            session.tick()
            if session.stats.frames_received > seen and perf.raw_world is not None:
                seen = session.stats.frames_received
                h, _t, names = evaluated_heads_tails(obj)
                at = {n: i for i, n in enumerate(names)}
                heads.append(h[[at[n] for n in rest.bone_names]])
                ok = perf.raw_states is None or perf.raw_states[J["SpineBase"]] > 0
                pelvis.append(perf.raw_world[J["SpineBase"]] if ok else np.full(3, np.nan))
            time.sleep(1.0 / 60.0)
        sigma = float(driver.pipeline.root.sigma)
        feet = tuple(driver.rig.bone_map.get(b, b) for b in driver.rig.preset.foot_bones.values())
        frame = RigFrame.from_rest(rest, driver.root_bone, feet)
    finally:
        session.stop()
    return np.array(heads), np.array(pelvis), sigma, frame


@pytest.mark.parametrize("use_ik", [False, True], ids=["fk", "ik"])
def test_live_capture_on_a_gltf_character_keeps_the_bounds_bake_keeps(use_ik, tmp_path):
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    krec = tmp_path / "ctk.krec"
    write_krec(krec, read_take(TAKE))
    rig_path = variants.build_variant("gltf", tmp_path, source="mixamo")
    heads, pelvis, sigma, frame = _live(rig_path, krec, use_ik=use_ik)
    assert len(heads) == 40  # a tick poses the newest frame: a loaded machine skips some
    live = check_root(frame, heads, pelvis, sigma)
    assert live.ok, live
    baked = score_bake(rig_path, TAKE, use_ik=use_ik)
    assert baked["bad_frames"] == 0, baked
    # The Hips heights live stay within what the bake makes of the whole take (the ticks sample it). Live
    # root motion measures the performer on the first frames it sees, the bake on the whole take: FK
    # heights differ by up to 4 cm on this take for that reason alone.
    hips = heads[:, frame.root, 2]
    assert baked["hips_min_m"] - 0.05 <= np.nanmin(hips) <= np.nanmax(hips) <= baked["hips_max_m"] + 0.05
    assert live.sink <= baked["sink"] + 0.02
