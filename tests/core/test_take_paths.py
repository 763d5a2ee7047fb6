"""The whole-take paths of the bake (``PlausibilityGate.update_take``, ``TurningFilter.relabel_take``) against the
frame-by-frame calls live capture makes: the same bodies to the bit, the same state after, on real takes with
faults put in (teleports, lost legs, malformed frames) and a sensor's label swap. (The gate's reference median
against numpy's: tests/core/test_plausibility.py.)"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from kinect_retarget.cli.eval import world_bodies
from kinect_retarget.core import plausibility as G
from kinect_retarget.core import turning as T
from kinect_retarget.core.skeleton import J, MIRROR, NOT_TRACKED
from kinect_retarget.io import read_take
from tests.conftest import SAMPLES

TAKES = [SAMPLES / "labanotation" / "Ges01_wavehand.csv", SAMPLES / "labanotation" / "Ges04_comehere.csv",
         SAMPLES / "keraal" / "G3-Kinect-CTK-P1T1-Unknown-C-0.txt"]


def world(path):
    t, p, s, _ = world_bodies(read_take(path))
    return t, np.array(p, dtype=np.float64), np.array(s, dtype=np.int8)


def with_faults(t, p, s):
    """A copy of the take with what the gate must catch: a knee teleport, a leg lost for a while, an absent
    body, and malformed frames (an infinite joint, a body spanning 8 m, a flat one, a reported NaN)."""
    p, s = p.copy(), s.copy()
    n = len(t)
    p[n // 5:n // 5 + 3, J["KneeLeft"]] += (0.0, -0.6, 0.0)
    p[n // 3:n // 3 + 15, [J["KneeRight"], J["AnkleRight"], J["FootRight"]]] = np.nan
    s[n // 3:n // 3 + 15, [J["KneeRight"], J["AnkleRight"], J["FootRight"]]] = NOT_TRACKED
    p[n // 2] = np.nan
    s[n // 2] = NOT_TRACKED
    p[n // 2 + 2, J["Head"]] = np.inf
    p[n // 2 + 4] = p[n // 2 + 4] * 4.0
    p[n // 2 + 6, :, 2] = 1.0
    p[n // 2 + 8, J["WristLeft"]] = np.nan  # still reported: malformed
    return p, s


def same(a, b):
    return np.array_equal(a, b, equal_nan=True)


@pytest.mark.parametrize("path", TAKES, ids=lambda p: p.stem)
@pytest.mark.parametrize("faults", [False, True])
def test_the_gate_over_a_take_is_the_gate_frame_by_frame(path, faults):
    t, p, s = world(path)
    if faults:
        p, s = with_faults(t, p, s)
    one = G.PlausibilityGate()
    rows = [one.update(t[i], p[i], s[i]) for i in range(len(t))]
    take = G.PlausibilityGate()
    out_p, out_s = take.update_take(t, p, s)
    assert same(out_p, np.stack([r.positions for r in rows])) and same(out_s, np.stack([r.states for r in rows]))
    assert take.counts == one.counts and take.rejected == one.rejected and take.frames == one.frames
    assert take.last_rejection == one.last_rejection and same(take.reference, one.reference)
    assert same(take._last_pos, one._last_pos) and same(take._last_t, one._last_t)
    if faults:  # the faults reached the rules they are meant for
        assert take.rejected == 4 and take.counts["teleport"] > 0
        assert (out_s[len(t) // 3 + 10, [J["KneeRight"], J["AnkleRight"]]] > NOT_TRACKED).all()  # stood


def test_a_disabled_gate_and_a_take_without_states_agree_too():
    t, p, s = world(TAKES[0])
    p, s = with_faults(t, p, s)
    for gate_kw, states in (({"enabled": False}, s), ({}, None)):
        one = G.PlausibilityGate(**gate_kw)
        rows = [one.update(t[i], p[i], None if states is None else states[i]) for i in range(len(t))]
        out_p, out_s = G.PlausibilityGate(**gate_kw).update_take(t, p, states)
        assert same(out_p, np.stack([r.positions for r in rows])) and same(out_s, np.stack([r.states for r in rows]))


def test_frames_surely_well_formed_are_well_formed_and_most_real_ones_are():
    rng = np.random.default_rng(7)
    t, plain, plain_s = world(TAKES[2])
    assert G.surely_well_formed(plain, plain_s).mean() > 0.95  # the test spares malformed_reason most frames
    p, s = with_faults(t, plain, plain_s)
    noisy = p + rng.normal(scale=0.3, size=p.shape)  # some bodies wider than a person, some not
    squeezed = p * (1.0, 1.0, 1e-3)  # nearly flat
    for q in (p, noisy, squeezed):
        sure = G.surely_well_formed(q, s)
        for i in np.flatnonzero(sure):
            assert G.malformed_reason(q[i], s[i], up_axis=2) is None
    assert not G.surely_well_formed(p, s)[len(t) // 2 + 2:len(t) // 2 + 9:2].any()


def swapped_midway(p, s):
    """The sensor's back-facing label swap from the middle of the take on (names change, joints stay)."""
    p, s = p.copy(), s.copy()
    half = len(p) // 2
    p[half:], s[half:] = p[half:][:, MIRROR], s[half:][:, MIRROR]
    return p, s


@pytest.mark.parametrize("path", TAKES, ids=lambda p: p.stem)
def test_relabelling_a_take_is_relabelling_frame_by_frame(path):
    t, p, s = world(path)
    p, s = swapped_midway(p, s)
    settings = replace(T.TurningSettings(), swaps=True)
    one, take = T.TurningFilter(settings), T.TurningFilter(settings)
    frames = take.relabel_take(t, p, s)
    regions = []
    for i in range(len(t)):
        a, b = one.relabel(t[i], p[i], s[i]), next(frames)
        assert same(a[0], b[0]) and same(a[1], b[1]) and one.region == take.region
        ra, rb = one.update(t[i], *a), take.update(t[i], *b)
        assert ra == rb
        regions.append(one.region)
    trades = T.pair_trades(t, p, s, settings)
    assert any(trades) and sum(x is None for x in trades) <= 2  # the swap was seen by the take-wide test
    assert regions[len(t) // 2 + 1] != regions[len(t) // 2 - 1]


def test_a_take_relabelled_after_earlier_frames_starts_from_their_last_body():
    t, p, s = world(TAKES[0])
    p, s = swapped_midway(p, s)
    half = len(t) // 2
    settings = replace(T.TurningSettings(), swaps=True)
    one, take = T.TurningFilter(settings), T.TurningFilter(settings)
    for i in range(half):  # both see the first half frame by frame; the second half swaps on its first frame
        one.update(t[i], *one.relabel(t[i], p[i], s[i]))
        take.update(t[i], *take.relabel(t[i], p[i], s[i]))
    frames = take.relabel_take(t[half:], p[half:], s[half:])
    for i in range(half, len(t)):
        assert same(one.relabel(t[i], p[i], s[i])[0], next(frames)[0]) and one.region == take.region
