"""The reader's wire protocol (docs/PROTOCOL.md): versioned NDJSON, one JSON object per line, each with a ``type``.

Reader → client (stdout, or a TCP bridge socket):

* ``hello`` first: ``protocol``, ``source``, ``joint_set``, ``fps``, ``space``, ``units`` and
  the other take header fields (``swaps_when_back_facing``, ``floor``, ``sensor``, ``meta``).
* ``frame``: the ``.krec`` frame fields (``t``, ``seq``, ``bodies``) plus ``sent``, the
  sender's wall clock (``time.time()``, seconds) when the line was written.
* ``status``: ``state`` plus free fields; a reply to a command carries ``cmd`` and ``ok``.
* ``error``: ``message``, ``kind`` (the exception class), ``fatal`` (the reader exits after it).

Client → reader (stdin): one command per line, ``{"cmd": NAME, ...arguments}``, for example
``{"cmd": "tilt", "degrees": 10}``; an optional ``id`` is echoed in the reply.

See docs/PROTOCOL.md for the whole description.
"""

from __future__ import annotations

import json

from ..core.skeleton import TakeHeader
from ..errors import FormatError
from ..io import jsonsafe
from ..io.krec import FORMAT, VERSION, header_from_dict, header_to_dict

PROTOCOL_VERSION = 1
TOKEN_ENV = "KINECT_RETARGET_TOKEN"
"""The environment variable that carries the bridge token to the reader (never its command line)."""
MAX_LINE_BYTES = 1 << 20
"""Longest line either side accepts (1 MiB; six 32-joint bodies with orientations are ~30 kB)."""

MESSAGE_TYPES = ("hello", "frame", "status", "error")
READER_COMMANDS = ("stop", "ping", "stats")
"""Commands the reader answers itself; any other (tilt, led, recalibrate_floor…) goes to ``Source.command``."""


class ProtocolError(FormatError):
    """A line that is not a valid protocol message (garbage, oversized, wrong version)."""


def encode(message: dict) -> bytes:
    """One message as a UTF-8 line ending in ``\\n``; NaN/inf are not allowed (JSON has none)."""
    data = (json.dumps(message, separators=(",", ":"), allow_nan=False) + "\n").encode("utf-8")
    if len(data) > MAX_LINE_BYTES:
        raise ProtocolError(f"message of {len(data)} bytes exceeds the {MAX_LINE_BYTES}-byte line limit")
    return data


def decode(line: bytes | str) -> dict:
    """A message dict from one line; ``ProtocolError`` if it is not a JSON object with a known ``type``."""
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise ProtocolError(f"line of {len(line)} bytes exceeds the {MAX_LINE_BYTES}-byte limit")
        try:
            line = line.decode("utf-8")
        except UnicodeDecodeError:
            raise ProtocolError("line is not UTF-8 text") from None
    try:
        obj = jsonsafe.loads(line)
    except jsonsafe.JSONRejected as e:
        raise ProtocolError(f"{e}: {_preview(line)}") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"not a JSON object: {_preview(line)}")
    kind = obj.get("type")
    if kind not in MESSAGE_TYPES:
        raise ProtocolError(f"unknown message type {kind!r}: {_preview(line)}")
    return obj


def decode_command(line: bytes | str) -> dict:
    """A command dict from one stdin line; ``ProtocolError`` unless it is an object with a string ``cmd``."""
    if isinstance(line, bytes):
        if len(line) > MAX_LINE_BYTES:
            raise ProtocolError(f"command line of {len(line)} bytes exceeds the {MAX_LINE_BYTES}-byte limit")
        line = line.decode("utf-8", errors="replace")
    try:
        obj = jsonsafe.loads(line)
    except jsonsafe.JSONRejected as e:
        raise ProtocolError(f"command is {e}: {_preview(line)}") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("cmd"), str):
        raise ProtocolError(f'a command must be an object like {{"cmd": "tilt", "degrees": 10}}: {_preview(line)}')
    return obj


def _preview(text: str, n: int = 80) -> str:
    text = text.strip()
    return repr(text if len(text) <= n else text[:n] + "…")


def hello_message(header: TakeHeader, **extra) -> dict:
    """The ``hello`` for a source's take header (the krec header fields minus format/version)."""
    fields = header_to_dict(header)
    fields.pop("format", None)
    fields.pop("version", None)
    return {"type": "hello", "protocol": PROTOCOL_VERSION, **fields, **extra}


def header_from_hello(message: dict) -> TakeHeader:
    """The take header a ``hello`` announces; ``ProtocolError`` for a wrong version or bad fields."""
    version = message.get("protocol")
    if version != PROTOCOL_VERSION:
        if isinstance(version, int) and version > PROTOCOL_VERSION:
            what = "update the add-on"
        else:
            what = "the reader and the add-on come from different versions; reinstall the add-on"
        raise ProtocolError(f"reader speaks protocol {version!r}, this client speaks {PROTOCOL_VERSION}: {what}")
    fields = {k: v for k, v in message.items() if k not in ("type", "protocol")}
    fields["format"], fields["version"] = FORMAT, VERSION
    try:
        return header_from_dict(fields, line=None)
    except FormatError as e:
        raise ProtocolError(f"bad hello: {e.reason}") from None


def status_message(state: str, **fields) -> dict:
    return {"type": "status", "state": state, **fields}


def error_message(message: str, *, kind: str = "ReaderError", fatal: bool = False, **fields) -> dict:
    return {"type": "error", "message": message, "kind": kind, "fatal": bool(fatal), **fields}

