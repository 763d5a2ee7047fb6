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

MAX_DEPTH = 32
"""Deepest nesting accepted (a frame is 4 deep: object, bodies, body, joint; meta may add a few)."""
MAX_DIGITS = 40
"""Longest run of digits in a number (a 64-bit body id is 20 digits; ids travel as strings anyway)."""

_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.DOTALL)
_NOT_BRACKETS = bytes(b for b in range(256) if b not in b"[]{}")
_OPENS = frozenset(b"[{")
_DIGIT_MARKS = bytes(57 if 48 <= b <= 57 else 32 for b in range(256))  # a digit reads "9", any other byte " "
_LONG_NUMBER = b"9" * (MAX_DIGITS + 1)


class JSONRejected(ValueError):
    """Text that is not JSON within our limits; ``str()`` is the reason, without the text."""


def nesting_depth(data: bytes) -> int:
    """The deepest bracket nesting of JSON text, strings left out (a scan, no recursion)."""
    return _depth(_STRING.sub(b'""', data) if b'"' in data else data)


def _depth(data: bytes) -> int:
    brackets = data.translate(None, _NOT_BRACKETS)
    depth = deepest = 0
    for c in brackets:
        if c in _OPENS:
            depth += 1
            if depth > deepest:
                deepest = depth
        else:
            depth -= 1
    return deepest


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
    # Both tests first on the text as it is: strings only add brackets and digits (taking them out joins no
    # digit runs), so only a test that fails is done again without them.
    opens = raw.count(b"[") + raw.count(b"{")
    long_number = _LONG_NUMBER in raw.translate(_DIGIT_MARKS)
    stripped = raw
    if (opens > max_depth or long_number) and b'"' in raw:
        stripped = _STRING.sub(b'""', raw)
        if opens > max_depth:
            opens = stripped.count(b"[") + stripped.count(b"{")
        if long_number:
            long_number = _LONG_NUMBER in stripped.translate(_DIGIT_MARKS)
    if opens > max_depth:  # fewer opening brackets cannot nest deeper
        depth = _depth(stripped)  # (a one-body frame of a take has about 30, and is not scanned)
        if depth > max_depth:
            raise JSONRejected(f"nested {depth} deep (at most {max_depth})")
    if long_number:
        raise JSONRejected(f"a number longer than {MAX_DIGITS} digits")
    try:
        return json.loads(data)
    except json.JSONDecodeError as e:
        raise JSONRejected(f"not JSON ({e.msg} at column {e.colno})") from None
    except (RecursionError, ValueError, TypeError, OverflowError, MemoryError) as e:
        raise JSONRejected(f"not JSON we accept ({type(e).__name__})") from None
