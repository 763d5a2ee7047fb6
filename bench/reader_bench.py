"""Receive-latency benchmark of the reader pipe: a take replayed by the real subprocess into a ReaderClient.

``make bench`` reports ``latency_recv_ms_p50``/``_p95`` from it: the reader's ``sent``
stamp (``time.time()`` just before the line is written) to the moment the client's I/O
thread has parsed the line into a ``Frame``. Both ends share the machine's clock.
"""

from __future__ import annotations

import os
import time

from kinect_retarget.reader.client import ReaderClient


def receive_latency(take_path: str | os.PathLike, *, speed: float = 1.0, timeout: float = 600.0,
                    extra_args: tuple[str, ...] = ()) -> dict:
    """Replay ``take_path`` once at ``speed`` and return the client's ``stats()`` plus
    ``wall_s`` (seconds from start to the take's end) and ``frames_drained``.

    Raises ``TimeoutError`` if the take has not ended after ``timeout`` seconds.
    """
    args = ["--source", "replay", "--input", str(take_path), "--speed", str(speed), *extra_args]
    t0 = time.monotonic()
    with ReaderClient(args, restart=False) as client:
        if not client.wait_status(("ended", "failed", "stopped"), timeout):
            raise TimeoutError(f"replay of {take_path} did not end within {timeout} s")
        wall = time.monotonic() - t0
        drained = len(client.drain())
        stats = client.stats()
    stats.update(wall_s=wall, frames_drained=drained)
    return stats


if __name__ == "__main__":  # python -m kinect_retarget.reader.bench TAKE [SPEED]
    import json
    import sys

    print(json.dumps(receive_latency(sys.argv[1], speed=float(sys.argv[2]) if len(sys.argv) > 2 else 1.0),
                     indent=2))
