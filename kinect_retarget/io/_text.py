"""Shared plumbing of the text importers: decode a file, walk its lines, parse numbers with file:line errors.

Every importer reads the whole file (the formats are small: minutes of
capture are a few MB), so a malformed byte, a short line or a NaN is found
before any frame is handed out, and the error names the file and the 1-based
line. Nothing here can loop without consuming input, so no input hangs.
"""

from __future__ import annotations

import gzip
import os
import zlib
from pathlib import Path
from typing import Iterator

import numpy as np

from ..errors import ConfigError, FormatError

MAX_FILE_BYTES = 512 * 1024 * 1024


def check_fps(fps: float) -> float:
    """``fps`` as a float; ``ConfigError`` unless it is a finite positive number."""
    try:
        value = float(fps)
    except (TypeError, ValueError):
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise ConfigError(f"fps must be a positive number, got {fps!r}")
    return value


def read_text(path: str | os.PathLike, *, what: str) -> str:
    """The file's text (UTF-8, BOM allowed); ``FormatError`` for empty, binary or non-UTF-8 files.

    ``what`` names the format in messages, e.g. ``"NTU RGB+D skeleton"``. A
    name ending in ``.gz`` is decompressed first (a truncated or corrupt
    archive is a ``FormatError``).
    """
    path = Path(path)
    raw = path.read_bytes()
    if len(raw) > MAX_FILE_BYTES:
        raise FormatError(f"{len(raw)} bytes is too large for a {what} file", path=path)
    if path.suffix.lower() == ".gz":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError, zlib.error) as e:
            raise FormatError(f"not a readable gzip file ({e}); expected a gzipped {what} file", path=path,
                              line=1) from None
        if len(raw) > MAX_FILE_BYTES:
            raise FormatError(f"more than {MAX_FILE_BYTES} bytes unpacked is too large for a {what} file", path=path)
    if not raw.strip():
        raise FormatError(f"empty file: expected a {what} file", path=path, line=1)
    nul = raw.find(b"\0")
    if nul >= 0:
        raise FormatError(f"binary data (a NUL byte) where {what} text was expected",
                          path=path, line=raw.count(b"\n", 0, nul) + 1)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text (byte 0x{raw[e.start]:02x}); expected a {what} file",
                          path=path, line=raw.count(b"\n", 0, e.start) + 1) from None
    return text


def numbered_lines(text: str) -> list[tuple[int, str]]:
    """``(line number, line without its end-of-line)`` for every non-blank line; CRLF and LF both work."""
    out = []
    for number, line in enumerate(text.split("\n"), start=1):
        line = line.rstrip("\r")
        if line.strip():
            out.append((number, line))
    return out


class LineCursor:
    """Hands out the non-blank lines of a file one at a time, knowing where it is for error messages."""

    def __init__(self, path: str | os.PathLike, text: str, *, what: str):
        self.path = Path(path)
        self.what = what
        self._lines = numbered_lines(text)
        self._next = 0

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self._lines)

    @property
    def line(self) -> int:
        """The number of the line handed out last (or 1 before the first)."""
        if self._next == 0:
            return 1
        return self._lines[self._next - 1][0]

    def take(self, expecting: str) -> str:
        """The next non-blank line; ``FormatError`` saying what was expected when the file has ended."""
        if self.exhausted:
            last = self._lines[-1][0] if self._lines else 1
            raise FormatError(f"file ends early: expected {expecting} (the file is truncated)",
                              path=self.path, line=last + 1)
        number, line = self._lines[self._next]
        self._next += 1
        return line

    def error(self, reason: str) -> FormatError:
        return FormatError(reason, path=self.path, line=self.line)

    def remaining(self) -> Iterator[tuple[int, str]]:
        while not self.exhausted:
            yield self._lines[self._next]
            self._next += 1


def parse_int(token: str, *, path, line: int, what: str, low: int | None = None, high: int | None = None) -> int:
    """An integer token within ``[low, high]``; ``FormatError`` naming ``what`` otherwise."""
    try:
        value = int(token)
    except ValueError:
        raise FormatError(f"{what} must be an integer, got {token!r}", path=path, line=line) from None
    if (low is not None and value < low) or (high is not None and value > high):
        bounds = f"{low if low is not None else '-inf'}..{high if high is not None else 'inf'}"
        raise FormatError(f"{what} {value} is outside {bounds}", path=path, line=line)
    return value


def parse_floats(tokens: list[str], *, path, line: int, what: str, first_column: int = 1) -> np.ndarray:
    """Finite floats ``(N,)`` from text tokens; ``FormatError`` naming the column for junk, NaN or inf.

    ``first_column`` is the 1-based column number of ``tokens[0]``, for messages.
    """
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        for k, t in enumerate(tokens):
            try:
                float(t)
            except ValueError:
                raise FormatError(f"{what}: column {first_column + k} is not a number ({t[:40]!r})",
                                  path=path, line=line) from None
        raise  # unreachable: one token above failed
    bad = ~np.isfinite(values)
    if bad.any():
        k = int(np.argmax(bad))
        raise FormatError(f"{what}: column {first_column + k} is {tokens[k]!r}; NaN and infinity are not allowed",
                          path=path, line=line)
    return values


def parse_states(values: np.ndarray, *, path, line: int, what: str) -> np.ndarray:
    """Tracking states ``(N,)`` int8 from floats that must be 0, 1 or 2."""
    ok = np.isin(values, (0.0, 1.0, 2.0))
    if not ok.all():
        k = int(np.argmin(ok))
        raise FormatError(f"{what}: tracking state {values[k]:g} must be 0, 1 or 2", path=path, line=line)
    return values.astype(np.int8)


def quaternions_or_nan(q: np.ndarray) -> np.ndarray:
    """``q (..., 4)`` w-x-y-z with all-zero rows (Kinect v2's leaf joints) replaced by NaN (no orientation)."""
    q = np.array(q, dtype=np.float64)
    q[np.all(q == 0.0, axis=-1)] = np.nan
    return q


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary name and a rename: never a half-written file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path
