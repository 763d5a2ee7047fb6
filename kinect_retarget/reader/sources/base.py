"""The interface every reader source implements."""

from __future__ import annotations

import argparse
from typing import Iterator

from ...core.skeleton import Frame, TakeHeader
from ...errors import ConfigError


class Source:
    """A stream of body frames for the reader subprocess.

    Lifecycle: ``add_arguments`` (class method) adds the source's own options to the
    reader's parser; ``__init__(args)`` validates them (raise ``DeviceError`` or
    ``ConfigError`` with what the user should do); ``open()`` acquires the device,
    socket or file and returns the take header (joint set, fps, space, swap flag);
    ``frames()`` yields frames until the source ends or ``close()`` is called from
    another thread; ``command(name, args)`` handles a command sent on the reader's
    stdin (tilt, led, recalibrate_floor…) and returns a dict for the reply, or
    raises ``ConfigError`` for commands it does not know. Positions leave the source
    in the joint set and space its header declares (k4abt converts to Kinect camera
    space at the source).

    Threads: ``frames()`` runs on the reader's source thread while ``command()``
    runs on its command thread, so a source's ``command()`` must be safe against
    a running ``frames()``. Raise ``DeviceError`` from ``open()`` for a missing
    SDK or device (the reader exits with code 2 and is not restarted); an error
    inside ``frames()`` exits with code 1 and the client restarts the reader.
    """

    name = "base"

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        pass

    def __init__(self, args: argparse.Namespace):
        self.args = args

    def open(self) -> TakeHeader:
        raise NotImplementedError

    def frames(self) -> Iterator[Frame]:
        raise NotImplementedError

    def command(self, name: str, args: dict) -> dict:
        raise ConfigError(f"source {self.name!r} does not understand command {name!r}")

    def close(self) -> None:
        pass
