"""OSC sender latency: a sender's last datagram of a frame → that frame on the reader's stdout, per profile.

Each profile's encoder (``tests/core/osc_senders.py``, written from the sender's source) sends a
recorded take over UDP on 127.0.0.1 to the real reader subprocess at 30 frames/s in real time. The
latency of frame k is the reader's ``sent`` stamp (``time.time()`` just before the line is written)
minus the wall clock right after the sender's last datagram of frame k; both ends share the clock.
Nothing here asserts a speed.
"""

from __future__ import annotations

import socket
import sys
import time

import numpy as np

from kinect_retarget.io import read_take
from kinect_retarget.reader.client import ReaderClient

from .takes import REPO

PROFILE_FIXTURES = {"nimate": "nimate", "osceleton": "osceleton", "osceleton_kinectsdk": "osceleton_kinectsdk",
                    "osceleton_kinectsdk2": "osceleton_kinectsdk2", "kinectv2osc": "kinectv2osc",
                    "nuitrack": "nuitrack"}
TAKE = REPO / "samples" / "labanotation" / "Ges01_wavehand.csv"


def _encoders():
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from tests.core.osc_senders import SENDERS

    return SENDERS


def osc_frame_latency(n_frames: int = 90, fps: float = 30.0) -> dict:
    """``osc_latency_ms_p50_<profile>`` / ``_p95_<profile>`` for every profile, and ``osc_latency_frames``."""
    senders = _encoders()
    frames = read_take(TAKE).frames[:n_frames]
    out: dict = {"osc_latency_frames": len(frames)}
    for profile, fixture in PROFILE_FIXTURES.items():
        datagrams, _ = senders[fixture](frames)
        args = ["--source", "osc", "--osc-format", profile, "--port", "0", "--frame-gap", "0.5"]
        last_sent: list[float] = []
        with ReaderClient(args, restart=False) as client:
            if not client.wait_status("running", 30):
                raise RuntimeError(f"osc reader for {profile} did not start: {client.last_error}")
            port = client.header.meta["osc"]["port"]
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            t0 = time.monotonic()
            for k, frame in enumerate(datagrams):
                while time.monotonic() < t0 + k / fps:
                    time.sleep(0.001)
                for d in frame:
                    sock.sendto(d, ("127.0.0.1", port))
                last_sent.append(time.time())
            sock.close()
            client.wait_frames(len(datagrams), 10)
            got = client.drain()
        lat = np.array([(f.sent - last_sent[f.seq]) * 1000.0 for f in got
                        if f.sent is not None and f.seq < len(last_sent)])
        out[f"osc_latency_ms_p50_{profile}"] = float(np.percentile(lat, 50)) if lat.size else float("nan")
        out[f"osc_latency_ms_p95_{profile}"] = float(np.percentile(lat, 95)) if lat.size else float("nan")
        out[f"osc_latency_frames_{profile}"] = int(lat.size)
    return out


def rows(f: dict) -> list[tuple[str, str, str, str]]:
    """The BENCHMARKS.md rows: one per profile."""
    out = []
    for profile in PROFILE_FIXTURES:
        p50, p95 = f.get(f"osc_latency_ms_p50_{profile}"), f.get(f"osc_latency_ms_p95_{profile}")
        if p50 is None:
            continue
        out.append((f"OSC {profile}: sender's last datagram → frame on reader stdout p50 / p95",
                    f"osc_latency_ms_p50/_p95_{profile}", f"{p50:.2f} ms / {p95:.2f} ms", "—"))
    return out


if __name__ == "__main__":  # python -m kinect_retarget.bench.osc_latency
    import json

    print(json.dumps(osc_frame_latency(), indent=2))
