"""Step generators: long offline work split into bounded pieces.

A ``*_steps`` function is a generator that does its work a piece at a time,
yields ``(frames done, frames)`` after each piece and returns its result; a
modal job (the add-on's Check Installation) does one piece per timer event, so
Blender never blocks for the whole job. ``drain`` runs one to its end at once,
which is what the plain functions (``PerformerPipeline.run``, ``bake_take`` …) do.
"""

from __future__ import annotations

from typing import Callable, Generator, TypeVar

T = TypeVar("T")


def drain(steps: Generator[tuple[int, int], None, T], progress: Callable[[int, int], None] | None = None) -> T:
    """Run ``steps`` to its end and return its value; ``progress(done, frames)`` after each piece when
    given. The generator is closed (its clean-up runs) also when ``progress`` raises."""
    try:
        while True:
            try:
                done = next(steps)
            except StopIteration as end:
                return end.value
            if progress is not None:
                progress(*done)
    finally:
        steps.close()


__all__ = ["drain"]
