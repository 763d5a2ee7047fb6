"""JSON from outside, parsed within limits: nesting depth and number length are checked before parsing.

Python's ``json.loads`` recurses once per ``[`` or ``{`` (a line of 200,000 ``[`` raises
``RecursionError``, which is not a ``ValueError``) and ``int()`` refuses more than 4,300
digits with a ``ValueError`` of its own. ``loads`` turns both, and anything else the
parser raises, into ``JSONRejected`` with a short reason, and refuses nesting deeper than
``MAX_DEPTH`` and numbers longer than ``MAX_DIGITS`` digits before the parser sees them.
Every decoder of received or read JSON (reader protocol lines, reader commands, the
bridge's auth line, ``.krec`` takes) goes through it. Limits: docs/PROTOCOL.md.
"""

from __future__ import annotations

import json
import re

import numpy as np

MAX_DEPTH = 32
"""Deepest nesting accepted (a frame is 4 deep: object, bodies, body, joint; meta may add a few)."""
MAX_DIGITS = 40
"""Longest run of digits in a number (a 64-bit body id is 20 digits; ids travel as strings anyway)."""

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_DELTA = np.zeros(256, dtype=np.int8)
_DELTA[[ord("["), ord("{")]] = 1
_DELTA[[ord("]"), ord("}")]] = -1


class JSONRejected(ValueError):
    """Text that is not JSON within our limits; ``str()`` is the reason, without the text."""


def nesting_depth(data: bytes) -> int:
    """The deepest bracket nesting of JSON text, strings left out (a vectorised scan, no recursion)."""
    return _depth(_STRING.sub(b'""', data) if b'"' in data else data)


def _depth(data: bytes) -> int:
    if not data:
        return 0
    delta = _DELTA[np.frombuffer(data, dtype=np.uint8)]
    delta = delta[delta != 0]
    if not delta.size:
        return 0
    return int(np.cumsum(delta, dtype=np.int32).max())


def _longest_digit_run(data: bytes) -> int:
    if not data:
        return 0
    codes = np.frombuffer(data, dtype=np.uint8)
    breaks = np.flatnonzero((codes < 48) | (codes > 57))
    if not breaks.size:
        return len(data)
    return int(max(breaks[0], len(data) - 1 - breaks[-1], (np.diff(breaks).max() - 1) if breaks.size > 1 else 0))


def loads(data: bytes | str, *, max_depth: int = MAX_DEPTH):
    """The parsed value of ``data``; ``JSONRejected`` for invalid text, too deep a nesting or too long a number."""
    if isinstance(data, str):
        raw = data.encode("utf-8", errors="surrogatepass")
    else:
        raw = bytes(data)
        try:
            data = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise JSONRejected("not UTF-8 text") from None
    stripped = _STRING.sub(b'""', raw) if b'"' in raw else raw
    depth = _depth(stripped)
    if depth > max_depth:
        raise JSONRejected(f"nested {depth} deep (at most {max_depth})")
    if _longest_digit_run(stripped) > MAX_DIGITS:
        raise JSONRejected(f"a number longer than {MAX_DIGITS} digits")
    try:
        return json.loads(data)
    except json.JSONDecodeError as e:
        raise JSONRejected(f"not JSON ({e.msg} at column {e.colno})") from None
    except (RecursionError, ValueError, TypeError, OverflowError, MemoryError) as e:
        raise JSONRejected(f"not JSON we accept ({type(e).__name__})") from None
