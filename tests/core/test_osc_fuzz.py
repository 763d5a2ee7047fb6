"""The osc source's datagram handling never raises, whatever arrives (seeded random fuzz, in process),
and its caps hold: datagram size, users per frame, 5000-digit user numbers."""

from __future__ import annotations

import random
import struct

import numpy as np
import pytest

from kinect_retarget.reader.main import build_parser
from kinect_retarget.reader.sources.osc import OscSource
from tests.core.osc_senders import SENDERS, bundle, message
from kinect_retarget.io import read_take
from tests.conftest import REPO

FORMATS = ("auto", "nimate", "osceleton", "osceleton_kinectsdk", "osceleton_kinectsdk2", "kinectv2osc", "nuitrack")


def source(*extra: str) -> OscSource:
    args = build_parser(OscSource).parse_args(["--source", "osc", "--port", "0", *extra])
    return OscSource(args)


@pytest.fixture(scope="module")
def valid():
    take = read_take(REPO / "samples" / "labanotation" / "Ges01_wavehand.csv")
    return {k: [d for f in enc(take.frames[:5])[0] for d in f] for k, enc in SENDERS.items()}


def _mutations(rng: random.Random, base: bytes) -> bytes:
    data = bytearray(base)
    for _ in range(rng.randrange(1, 6)):
        kind = rng.randrange(5)
        if kind == 0 and data:
            data[rng.randrange(len(data))] = rng.randrange(256)
        elif kind == 1:
            data = data[:rng.randrange(len(data) + 1)]
        elif kind == 2:
            at = rng.randrange(len(data) + 1)
            data[at:at] = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 12)))
        elif kind == 3 and len(data) >= 8:
            at = rng.randrange(len(data) - 4)
            data[at:at + 4] = struct.pack(">f", rng.choice([float("nan"), float("inf"), -float("inf"), 1e38]))
        elif kind == 4 and len(data) >= 8:
            at = rng.randrange(len(data) - 4)
            data[at:at + 4] = struct.pack(">i", rng.choice([0x7FFFFFFF, -1, 1 << 30, 65536]))
    return bytes(data)


@pytest.mark.parametrize("fmt", FORMATS)
def test_random_and_mutated_datagrams_never_raise(fmt, valid):
    rng = random.Random(sum(map(ord, fmt)))
    src = source("--osc-format", fmt)
    pool = [d for ds in valid.values() for d in ds]
    n = 3000
    for i in range(n):
        if i % 3 == 0:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
        else:
            data = _mutations(rng, rng.choice(pool))
        for frame in src.handle_datagram(data):
            for body in frame.bodies:
                finite = np.isfinite(body.positions).all(axis=1)
                assert (np.abs(body.positions[finite]) <= 100.0).all()
                assert set(np.unique(body.states)) <= {0, 1, 2}
    c = src.counts
    assert c["datagrams"] == n
    assert c["rejected"] == sum(c[k] for k in ("malformed", "unknown_addresses", "oversize", "nonfinite",
                                               "out_of_range", "ignored_expressions"))
    assert c["rejected"] > n // 2


def test_five_thousand_digit_user_is_malformed_not_a_crash():
    src = source("--osc-format", "nimate")
    data = message("/Right_Hand_" + "9" * 5000, (1.0, "f"), (2.0, "f"), (3.0, "f"))
    assert src.handle_datagram(data) == []
    assert src.counts["malformed"] == 1 and src.counts["rejected"] == 1


def test_oversize_datagram_is_dropped_and_counted():
    src = source("--osc-format", "osceleton", "--max-datagram", "2048")
    msgs = [message("/joint", ("head", "s"), (u, "i"), (0.5, "f"), (0.5, "f"), (2.0, "f")) for u in range(1400)]
    big = bundle(msgs)  # one 56 kB bundle of 1,400 bodies
    assert len(big) > 50000
    assert src.handle_datagram(big) == [] and src.counts["oversize"] == 1
    assert src.counts["joints"] == 0


def test_users_per_frame_are_capped():
    src = source("--osc-format", "osceleton", "--max-users", "6")
    msgs = [message("/joint", (name, "s"), (u, "i"), (0.5, "f"), (0.5, "f"), (2.0, "f"))
            for u in range(40) for name in ("head", "neck")]
    frames = []
    for m in msgs:
        frames += src.handle_datagram(m)
    frames += [src._flush()]
    assert len(frames[-1].bodies) == 6 and src.counts["users_over_cap"] == 34


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_joint_is_rejected_without_touching_the_frame(bad):
    src = source("--osc-format", "osceleton_kinectsdk2")
    ok = message("/osceleton2/joint", ("head", "s"), (0, "i"), (1, "i"), (1.0, "f"), (-1500.0, "f"),
                 (2500.0, "f"), (1.0, "f"), (0.0, "d"))
    nan = message("/osceleton2/joint", ("head", "s"), (0, "i"), (1, "i"), (bad, "f"), (-1500.0, "f"),
                  (2500.0, "f"), (1.0, "f"), (0.0, "d"))
    assert src.handle_datagram(ok) == []
    assert src.handle_datagram(nan) == []  # not a repeat of head: the frame is not split by it
    assert src.counts["nonfinite"] == 1
    frame = src._flush()
    np.testing.assert_allclose(frame.bodies[0].positions[3], (0.001, 1.5, 2.5))
