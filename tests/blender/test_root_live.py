"""Live capture on a glTF-imported character gives what ``bake`` gives and keeps the root bounds
(docs/EVALUATION.md, "Root motion on real rigs"): the real reader subprocess replays a take, the session
poses every frame of it in order (``live_drive``: deterministic, however busy the machine), and each
posed frame is scored by ``core.rootbounds.check_root``, the checker the evaluation scores a bake with.

* a real KERAAL take, IK off and on: the Hips live and baked agree frame by frame, and both keep the bounds;
* simulator fault takes (docs/SIMULATOR.md "Fault injection"), 2 s each: two people whose tracking ids
  swap mid-take (each character keeps following its own performer), a body that enters and leaves, a
  body cropped at the knees: the bounds hold on every frame.
"""

from __future__ import annotations

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from kinect_retarget.blender.config import SlotConfig  # noqa: E402
from kinect_retarget.blender.takes.headless import bake_results, copy_rig  # noqa: E402
from kinect_retarget.cli.eval_root import baked_heads  # noqa: E402
from kinect_retarget.core import rootbounds  # noqa: E402
from kinect_retarget.core.rootbounds import check_root  # noqa: E402
from kinect_retarget.core.rootmotion import root_rig_for  # noqa: E402
from kinect_retarget.core.simulator import simulate_take  # noqa: E402
from kinect_retarget.core.skeleton import J, Take  # noqa: E402
from kinect_retarget.io import bvh  # noqa: E402
from kinect_retarget.core.takeplan import slot_tracks  # noqa: E402
from kinect_retarget.io.krec import read_krec, write_krec  # noqa: E402
from tests.blender.live_drive import capture, first_frames  # noqa: E402
from tests.conftest import SAMPLES  # noqa: E402


TAKE = SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"
HOP = SAMPLES / "bvh" / "scaled_131_03.bvh"
FRAMES = 90  # 3 s at 30 fps: the live calibration's first second and two more
FAULT_FRAMES = 60  # 2 s: the faults happen at fractions of the take (an id swap over 40–70 %…)
SAME_M = 1e-4
"""Live and baked Hips, given the same performer measurement: the same chain runs on the same frames, so
they differ only by the float32 of Blender's evaluated bone heads (measured: under 1e-7 m)."""
FEET_M = 0.02
"""Live and baked ankles (foot heads) with IK: both put a reachable ankle on the same target, the bake on
trimmed copies of the rig, live by solving the limb on the user's own bones (``IKRig.solve_limbs``), so
they agree to float noise (measured: under 1 mm); 2 cm is the floor tolerance of the root bounds, and the
fault this guards against left them 24 cm apart (median) with the ankles 15 cm above a planted foot's."""
PLANTED_M = 0.03
"""A planted foot's ankle stands at the rig's rest ankle height; IK puts it there (foot lock), to within
this much (measured: under 5 mm; the fault this guards against: 15 cm)."""


def _open(rig_path, copies: int = 1) -> list[str]:
    """Open the rig file; ``copies`` armatures in it (copies share the armature data, as bake's do)."""
    bpy.ops.wm.open_mainfile(filepath=str(rig_path))
    obj = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    return [obj.name] + [copy_rig(obj, f".{k:03d}").name for k in range(1, copies)]


@pytest.mark.parametrize("use_ik", [False, True], ids=["fk", "ik"])
def test_live_capture_gives_the_hips_bake_gives_and_keeps_the_bounds(gltf_rig, use_ik, tmp_path):
    if not TAKE.is_file():
        pytest.skip(f"{TAKE} not in samples/")
    krec = first_frames(TAKE, FRAMES, tmp_path / "ctk.krec")
    baked = bake_results(krec, gltf_rig, use_ik=use_ik, report=lambda _m: None)
    bake_heads = baked_heads(baked)[0]
    sigma = baked.sigmas[0]
    # Live root motion measures the performer on what it has seen so far (the first second), the bake
    # on the whole take; the slot is given the bake's measurement as the sidebar's T-pose calibration
    # gives one, so the comparison is of the chain, not of two measurements on different evidence.
    hip = root_rig_for(baked.rig).hip_height / sigma
    name = _open(gltf_rig)[0]
    run = capture([SlotConfig(name, use_ik=use_ik, calibration={"performer_hip_height": hip})], krec)
    assert run.frames == FRAMES  # every frame of the take, posed in order
    frame = run.frame[0]
    assert run.sigma[0] == pytest.approx(sigma, rel=1e-9)
    live_hips, bake_hips = run.heads[0][:, frame.root], bake_heads[:, frame.root]
    assert np.isfinite(live_hips).all() and np.isfinite(bake_hips).all()
    gap = np.linalg.norm(live_hips - bake_hips, axis=-1)
    assert gap.max() <= SAME_M, (gap.max(), int(gap.argmax()))
    live = check_root(frame, run.heads[0], run.pelvis[0], run.sigma[0])
    assert live.ok and live.frames == FRAMES, live
    res = baked.results[0]
    pelvis = np.where((res.input_states[:, J["SpineBase"]] > 0)[:, None], res.input_joints[:, J["SpineBase"]],
                      np.nan)
    # The same input frame by frame, but for its height: this take's header has no floor or sensor height,
    # so live capture places the camera by the default (a level sensor 0.8 m up) before it has seen the
    # feet, the bake by the whole take's feet (docs/DESIGN.md#camera-pose). The root is measured from
    # the ankles, so the Hips do not move with it.
    np.testing.assert_allclose(run.pelvis[0][:, :2], pelvis[:, :2], atol=1e-9)
    assert np.ptp(run.pelvis[0][:, 2] - pelvis[:, 2]) < 1e-9
    assert check_root(frame, bake_heads, pelvis, sigma).ok
    if use_ik:
        _feet_on_their_targets(baked, run, bake_heads)


def _feet_on_their_targets(baked, run, bake_heads) -> None:
    """Live IK ankles are the bake's, never under the floor, and on the floor where the input foot is planted."""
    rig, frame = baked.rig, run.frame[0]
    feet = [rig.rest.index(rig.bone_map.get(b, b)) for b in rig.preset.foot_bones.values()]
    live = run.heads[0]
    gap = np.linalg.norm(live[:, feet] - bake_heads[:, feet], axis=-1)
    assert gap.max() <= FEET_M, (gap.max(), np.unravel_index(int(gap.argmax()), gap.shape))
    sink = frame.floor_z - live[:, list(frame.feet), 2].min()
    assert sink <= rootbounds.SINK, sink
    # Planted: the input ankle within 3 cm of its lowest in the take and still (under 0.15 m/s).
    res = baked.results[0]
    rest_ankle = rig.rest.world_heads()[feet, 2] - frame.floor_z
    for k, joint in enumerate(("AnkleLeft", "AnkleRight") if "Left" in rig.rest.bone_names[feet[0]] else
                              ("AnkleRight", "AnkleLeft")):
        ankle = res.input_joints[:, J[joint]]
        tracked = res.input_states[:, J[joint]] > 0
        speed = np.r_[np.inf, np.linalg.norm(np.diff(ankle, axis=0), axis=-1) * 30.0]
        planted = tracked & (ankle[:, 2] <= np.nanmin(ankle[tracked, 2]) + 0.03) & (speed < 0.15)
        assert planted.sum() >= 10, (joint, planted.sum())  # the take stands on both feet most of the time
        height = live[planted, feet[k], 2] - frame.floor_z - rest_ankle[k]
        assert np.abs(height).max() <= PLANTED_M, (joint, height.min(), height.max())


def _truth() -> Take:
    """The hop of CMU 131_03 as ground truth, its first 2 s."""
    truth = bvh.bvh_to_take(HOP)
    return Take(truth.header, truth.frames[:int(round(FAULT_FRAMES * truth.header.fps / 30.0))])


def _fault_take(mode: str, tmp_path):
    """``_truth`` seen by the simulated Kinect with fault ``mode``: ``(take, truth dict, .krec path)``."""
    take, info = simulate_take(_truth(), seed=1, faults=(mode,))
    path = tmp_path / f"{mode}.krec"
    write_krec(path, take)
    return take, info, path


def _hips_in_bounds(run, k: int) -> rootbounds.RootCheck:
    check = check_root(run.frame[k], run.heads[k], run.pelvis[k], run.sigma[k])
    assert check.ok, (k, check)
    return check


def test_an_id_swap_between_two_people_does_not_swap_the_characters(gltf_rig, tmp_path):
    take, info, krec = _fault_take("id_swap", tmp_path)
    swapped = np.flatnonzero(info["fault_frames"])
    assert len(take.body_ids) == 2 and 0 < swapped[0] and swapped[-1] < len(take.frames) - 1
    names = _open(gltf_rig, copies=2)
    run = capture([SlotConfig(n, use_ik=False) for n in names], krec, take_dir=tmp_path / "takes")
    assert run.frames == len(take.frames)
    assert run.session.ids.swaps == 2  # into the swap and out of it
    assert any("tracking ids swapped" in text for _t, text in run.session.faults)
    for k in range(2):
        _hips_in_bounds(run, k)
    # The two people stand 1.2 m apart all take long. A character that followed the id instead of its
    # performer would jump to where the other one is (about 2 m at σ ≈ 1.7) in one frame, twice.
    hips = [run.heads[k][:, run.frame[k].root] for k in range(2)]
    both = np.isfinite(hips[0]).all(-1) & np.isfinite(hips[1]).all(-1)
    assert both[swapped].all() and both.sum() >= len(take.frames) - 2
    for h in hips:
        step = np.linalg.norm(np.diff(h[both], axis=0), axis=-1)
        assert step.max() < rootbounds.STEP, step.max()
    # Each slot was fed its own person's body on every frame: the performer's slot the performer's
    # pelvis as the same simulation without the swap reports it, the other slot the other person's.
    clean, _ = simulate_take(_truth(), seed=1)
    _t, p, st = clean.arrays("1")
    own = run.session.camera.apply(p, st)[0][:, J["SpineBase"]]
    performer = int(np.argmin([np.linalg.norm(run.pelvis[k][0] - own[0]) for k in range(2)]))
    fed = run.pelvis[performer]
    ok = np.isfinite(fed).all(-1)
    assert ok[swapped].all() and np.linalg.norm(fed[ok] - own[ok], axis=-1).max() < 0.05
    other = run.pelvis[1 - performer]
    assert np.nanmin(np.linalg.norm(other - own, axis=-1)) > 1.0
    # …and the performer's character moves as the performer does (σ × the pelvis's travel across the floor).
    h = hips[performer][ok]
    travel = run.sigma[performer] * (own[ok, :2] - own[ok][0, :2])
    assert np.linalg.norm((h[:, :2] - h[0, :2]) - travel, axis=-1).max() < 0.1
    # The recorded take says which body each slot showed: re-baked, the slots follow the same people.
    tracks = slot_tracks(read_krec(run.take), 2)
    assert tracks[performer][0].all()
    rebaked = run.session.camera.apply(tracks[performer][1], tracks[performer][2])[0][:, J["SpineBase"]]
    assert np.linalg.norm(rebaked - own, axis=-1).max() < 0.05


@pytest.mark.parametrize("mode", ["enter_leave", "cropped_knees"])
@pytest.mark.parametrize("use_ik", [False, True], ids=["fk", "ik"])
def test_a_body_entering_leaving_or_cropped_never_flies_off_or_sinks(gltf_rig, mode, use_ik, tmp_path):
    take, info, krec = _fault_take(mode, tmp_path)
    name = _open(gltf_rig)[0]
    run = capture([SlotConfig(name, use_ik=use_ik)], krec)
    assert run.frames == len(take.frames)
    posed = np.isfinite(run.heads[0][:, run.frame[0].root]).all(-1)
    present = np.array([bool(f.bodies) for f in take.frames])
    if mode == "enter_leave":
        assert not present[0] and not present[-1]  # it really enters and leaves
    assert (posed == present).all()  # posed on every frame with a body, held on the others
    check = _hips_in_bounds(run, 0)
    assert check.frames == present.sum()
    assert check.high <= rootbounds.HIGH and check.sink <= rootbounds.SINK
