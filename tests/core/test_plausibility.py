"""The plausibility gate: malformed bodies rejected with a reason, each per-joint rule, and the pipeline hook."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from kinect_retarget.cli.eval import world_bodies
from kinect_retarget.core import plausibility as G
from kinect_retarget.core import presets as P
from kinect_retarget.core import retarget as R
from kinect_retarget.core.pipeline import PerformerPipeline, PipelineSettings
from kinect_retarget.core.skeleton import INFERRED, J, MIRROR, NOT_TRACKED, TRACKED
from kinect_retarget.io.labanotation import read_labanotation_csv
from tests.conftest import SAMPLES
from tests.core._retarget_rigs import ybot_rest


def standing(x=0.0, y=2.5):
    """A standing performer in Blender world (floor z = 0), facing −Y."""
    pts = {"SpineBase": (0, 0, 0.95), "SpineMid": (0, 0.01, 1.2), "SpineShoulder": (0, 0.02, 1.45),
           "Neck": (0, 0.02, 1.53), "Head": (0, 0, 1.65), "ShoulderLeft": (0.18, 0.02, 1.42),
           "ElbowLeft": (0.2, 0.02, 1.15), "WristLeft": (0.21, 0, 0.92), "HandLeft": (0.21, 0, 0.86),
           "HandTipLeft": (0.21, 0, 0.8), "ThumbLeft": (0.21, -0.04, 0.86), "HipLeft": (0.09, 0, 0.93),
           "KneeLeft": (0.1, -0.02, 0.52), "AnkleLeft": (0.1, 0.02, 0.1), "FootLeft": (0.1, -0.1, 0.04)}
    p = np.zeros((25, 3))
    for name, v in pts.items():
        p[J[name]] = v
        twin = name.replace("Left", "Right")
        if twin != name:
            p[J[twin]] = (-v[0], v[1], v[2])
    return p + (x, y, 0.0)


def run_gate(bodies, states=None, dt=1 / 30):
    gate = G.PlausibilityGate()
    out = [gate.update(i * dt, b, None if states is None else states[i]) for i, b in enumerate(bodies)]
    return gate, out


# ---------------------------------------------------------------- malformed bodies

@pytest.mark.parametrize("make,reason", [
    (lambda p: np.where(True, p * (1, 1, 0) + (0, 0, 1.0), p), "flat body"),
    (lambda p: np.where(np.arange(25)[:, None] == 3, np.nan, p), "NaN"),
    (lambda p: np.where(np.arange(25)[:, None] == 0, np.inf, p), "infinite"),
    (lambda p: p + 1e6, "absurd"),
    (lambda p: p * 10.0, "not a person"),
    (lambda p: p * 0.01, "collapsed"),
    (lambda p: p[:20], "expected 25 joints"),
    (lambda p: p[:, :2], "coordinates"),
])
def test_malformed_bodies_are_rejected_with_a_short_reason(make, reason):
    bad = make(standing())
    got = G.malformed_reason(bad, up_axis=2)
    assert got is not None and reason in got and len(got) < 90
    assert G.malformed_reason(standing(), up_axis=2) is None


def test_absent_bodies_and_junk_never_raise():
    absent = np.full((25, 3), np.nan)
    assert G.malformed_reason(absent, np.zeros(25, np.int8)) is None
    assert G.malformed_reason(absent) is not None
    assert G.malformed_reason("not a body") is not None
    assert G.malformed_reason([[1, 2], [3]]) is not None
    assert G.malformed_reason(standing(), states=np.zeros(3)) is not None
    # An exactly planar body (synthetic) is flat even without an up axis.
    planar = standing()
    planar[:, 1] = 2.5
    assert "plane" in G.malformed_reason(planar)


def test_the_gate_rejects_a_flat_body_as_absent():
    gate = G.PlausibilityGate()
    flat = standing()
    flat[:, 2] = 0.9
    res = gate.update(0.0, flat)
    assert res.rejected and "flat" in res.rejected
    assert np.isnan(res.positions).all() and (res.states == NOT_TRACKED).all()
    assert "rejected 1 malformed body" in gate.summary()


# ---------------------------------------------------------------- per-joint rules

def test_a_clean_real_take_passes_untouched():
    take = read_labanotation_csv(SAMPLES / "labanotation" / "Ges01_wavehand.csv")
    t, p, s, _ = world_bodies(take)
    out_p, out_s, gate = G.gate_take(t, p, s)
    assert sum(gate.counts.values()) == 0 and gate.summary() == ""
    assert np.array_equal(out_s, s)
    assert np.allclose(out_p[np.isfinite(p)], p[np.isfinite(p)])


def test_a_joint_that_jumps_is_held_where_it_was():
    bodies = [standing() for _ in range(40)]
    for k in range(20, 24):
        bodies[k][J["KneeLeft"]] += (0.0, -0.5, 0.0)
    gate, out = run_gate(bodies)
    for k in range(20, 24):
        assert J["KneeLeft"] in out[k].flags
        assert out[k].states[J["KneeLeft"]] == NOT_TRACKED
        assert np.allclose(out[k].positions[J["KneeLeft"]], standing()[J["KneeLeft"]])
    assert out[20].flags[J["KneeLeft"]] == "teleport"
    assert not out[25].flags and gate.counts["teleport"] >= 1


def ramp(bodies, start, frames, joint, offset):
    """Move ``joint`` by ``offset`` over ``frames`` frames from ``start`` on (slowly: no teleport)."""
    for k in range(start, len(bodies)):
        bodies[k][J[joint]] = bodies[k][J[joint]] + min((k - start + 1) / frames, 1.0) * np.asarray(offset)


def test_bone_lengths_break_from_the_measured_ones():
    bodies = [standing() for _ in range(40)]
    knee, ankle = standing()[J["KneeLeft"]], standing()[J["AnkleLeft"]]
    ramp(bodies, 25, 6, "AnkleLeft", 0.6 * (knee - ankle))  # the shin shrinks from 0.42 m to 0.17 m
    gate, out = run_gate(bodies)
    assert gate.reference is not None
    assert out[35].flags.get(J["AnkleLeft"]) == "bone_length"
    assert J["KneeLeft"] not in out[35].flags


def test_a_label_swap_is_not_a_teleport():
    bodies = [standing() for _ in range(20)]
    for k in range(10, 20):
        bodies[k] = bodies[k][MIRROR]
    gate, out = run_gate(bodies)
    assert gate.counts["teleport"] == 0


def test_ankles_up_near_the_pelvis_while_standing_are_held():
    bodies = [standing() for _ in range(40)]
    for side in ("Left", "Right"):  # the real failure: pelvis and ankles within 10 cm in height
        ramp(bodies, 10, 8, "Ankle" + side, (0.0, -0.3, 0.76))
    gate, out = run_gate(bodies)
    assert J["AnkleLeft"] in out[20].flags and gate.counts["ankle_above_knee"] > 0
    # After STANCE_AFTER_S the lost legs stand under the hips, on the floor.
    late = out[-1]
    assert G.STANCE_ANKLE_Z <= late.positions[J["AnkleLeft"], 2] < 0.12
    assert late.positions[J["KneeLeft"], 2] > late.positions[J["AnkleLeft"], 2] + 0.3


def test_both_shins_level_while_upright_is_implausible_one_is_a_kick():
    kick = [standing() for _ in range(30)]
    ramp(kick, 10, 8, "AnkleLeft", (0.0, -0.4, 0.4))  # one shin swung level: a kick
    gate, _ = run_gate(kick)
    assert gate.counts["ankle_above_knee"] == 0
    both = [standing() for _ in range(30)]
    for side in ("Left", "Right"):
        ramp(both, 10, 8, "Ankle" + side, (0.0, -0.4, 0.4))
    gate, _ = run_gate(both)
    assert gate.counts["ankle_above_knee"] > 0


def test_a_pelvis_that_leaves_a_leg_behind():
    bodies = [standing() for _ in range(60)]
    for k in range(40, 60):  # the right leg stays where it was while the body walks 1.2 m away
        step = min(k - 39, 12) * 0.1
        bodies[k] = standing(x=step)
        for name in ("KneeRight", "AnkleRight", "FootRight"):
            bodies[k][J[name]] = standing()[J[name]]
    gate, out = run_gate(bodies)
    assert gate.counts["leg_left_behind"] + gate.counts["bone_length"] > 0
    assert J["AnkleRight"] in out[-1].flags or out[-1].positions[J["AnkleRight"], 0] > 0.5


def test_inferred_joints_stay_inferred():
    bodies = [standing() for _ in range(10)]
    states = np.full((10, 25), TRACKED, np.int8)
    states[:, J["WristLeft"]] = INFERRED
    _, out = run_gate(bodies, states)
    assert all(o.states[J["WristLeft"]] == INFERRED for o in out)


def test_untangle_ids_follows_each_body():
    a = np.stack([standing(x=-0.6 + 0.01 * f) for f in range(30)])
    b = np.stack([standing(x=0.6) for _ in range(30)])
    pos = np.stack([a, b])
    swapped = pos.copy()
    swapped[0, 10:20], swapped[1, 10:20] = pos[1, 10:20], pos[0, 10:20]
    fixed, _, n = G.untangle_ids(swapped)
    assert n == 2 and np.allclose(fixed, pos)


def test_the_id_tracker_follows_each_body_frame_by_frame_and_forgets_a_rebound_track():
    a = np.stack([standing(x=-0.6 + 0.01 * f) for f in range(30)])
    b = np.stack([standing(x=0.6) for _ in range(30)])
    pel = np.stack([a, b])[:, :, J["SpineBase"]]
    tracker = G.IdTracker(3)  # a third, empty track never swaps
    for f in range(30):
        raw = np.stack([pel[1, f], pel[0, f]]) if 10 <= f < 20 else pel[:, f]
        order = tracker.update(np.vstack([raw, np.full((1, 3), np.nan)]))
        assert np.allclose(np.vstack([raw, np.full((1, 3), np.nan)])[order][:2], pel[:, f])
        if f == 15:
            assert order == [1, 0, 2]
    assert tracker.swaps == 2 and tracker.order == [0, 1, 2]
    tracker.update(np.vstack([pel[::-1, 0], np.full((1, 3), np.nan)]))
    assert tracker.order == [1, 0, 2]
    tracker.forget(0)  # a new body on track 0: no crossing left, nothing to follow back
    assert tracker.order == [0, 1, 2] and not np.isfinite(tracker.last[0]).any()


# ---------------------------------------------------------------- the pipeline hook

@pytest.fixture(scope="module")
def rig():
    return R.bind(ybot_rest(), P.load_preset("mixamo"))


def test_live_steps_survive_malformed_bodies(rig):
    pipe = PerformerPipeline(rig, PipelineSettings(use_filter=False))
    good = standing()
    first = pipe.step(0.0, good)
    flat = good.copy()
    flat[:, 2] = 1.0
    nan = good.copy()
    nan[4] = np.nan
    huge = good * 1e5
    for k, bad in enumerate((flat, nan, huge, good[:12], np.where(np.isfinite(good), np.inf, good)), start=1):
        res = pipe.step(k / 30, bad, np.full(len(bad), TRACKED, np.int8) if len(bad) == 25 else None)
        assert res.rejected, k
        assert np.isfinite(res.quats).all() and np.isfinite(res.root_location).all()
        assert np.allclose(res.root_location, first.root_location, atol=1e-6)  # the pose holds
    assert "malformed" in pipe.message
    ok = pipe.step(1.0, good)
    assert ok.rejected is None


def test_a_take_with_a_flat_frame_bakes_and_holds(rig):
    bodies = np.stack([standing() for _ in range(20)])
    bodies[10, :, 2] = 0.9  # one flat frame: every joint at the same height
    res = PerformerPipeline(rig).run(np.arange(20) / 30, bodies)
    assert np.isfinite(res.root_location).all() and np.isfinite(res.quats).all()
    assert np.allclose(res.root_location[10], res.root_location[9])


def test_the_reference_median_is_numpys_nanmedian_bit_for_bit():
    # The gate keeps each segment's learnt lengths sorted and picks the middle two: np.nanmedian of the learnt
    # rows (NaN where a segment was not measured, a column with too few rows left unknown), to the bit.
    rng = np.random.default_rng(7)
    for _ in range(40):
        gate = G.PlausibilityGate(stance=False)
        drop = rng.random() * 0.5
        rows = []
        for i in range(G.REFERENCE_FRAMES + 5):
            p = standing() + rng.normal(size=(25, 3)) * 0.003
            st = np.where(rng.random(25) < drop, rng.choice([NOT_TRACKED, INFERRED], 25), TRACKED).astype(np.int8)
            before = gate._learnt
            res = gate.update(i / 30, p, st)
            assert not res.flags
            if gate._learnt > before:
                ok = res.states >= TRACKED
                both = ok[G._SEG[:, 0]] & ok[G._SEG[:, 1]]
                rows.append(np.where(both, np.linalg.norm(p[G._SEG[:, 1]] - p[G._SEG[:, 0]], axis=-1), np.nan))
        if len(rows) < G.MIN_REFERENCE_FRAMES:
            continue
        rows = np.array(rows)
        enough = np.isfinite(rows).sum(0) >= G.MIN_REFERENCE_FRAMES
        if not enough.any():
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # "All-NaN slice"
            expected = np.where(enough, np.nanmedian(np.where(enough, rows, 0.0), axis=0), np.nan)
        assert np.array_equal(gate.reference, expected, equal_nan=True)


def test_the_planar_bound_only_ever_spares_the_svd_of_solid_bodies():
    # malformed_reason skips the SVD when 4·det/trace² of the scatter matrix already puts the smallest
    # singular value far above PLANAR_M; whenever it does, the SVD agrees; a real body takes the shortcut.
    rng = np.random.default_rng(7)
    spared = 0
    for thickness in (0.0, 1e-6, 1e-5, 1e-4, 3e-4, 1e-3, 0.01, 0.1):
        for _ in range(200):
            q = standing() + rng.normal(size=(25, 3)) * 0.01
            q[:, 1] = 2.5 + rng.normal(size=25) * thickness
            centred = q - q.mean(0)
            smallest = np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(q))
            if G._far_from_planar(centred):
                spared += 1
                assert smallest >= np.sqrt(2.0) * G.PLANAR_M
            assert (G.malformed_reason(q) == "flat body: every joint on one plane") == (smallest < G.PLANAR_M)
    assert spared >= 600
    body = standing()
    assert G._far_from_planar(body - body.mean(0))
