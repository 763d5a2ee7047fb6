"""The seam between the session and the reader subprocess: start it, wait for its hello, read its health; devices.

The reader runs as its own process (docs/ARCHITECTURE.md#threads-and-processes
processes); ``reader.client.ReaderClient`` talks to it over its pipe. The
session calls only these functions, so the client's interface is absorbed here.
"""

from __future__ import annotations

from typing import Sequence

from ...core.skeleton import TakeHeader
from ...errors import ReaderError
from ...reader import client as client_mod
from ...reader import devices
from ...reader.client import SILENCE_RESTART_S, ReaderClient

HELLO_TIMEOUT_S = 15.0


def start_client(reader_args: Sequence[str], *, python: str | None = None, env: dict | None = None,
                 clock=None, silence_restart: float | None = None):
    """A started ``reader.client.ReaderClient`` running ``python -m kinect_retarget.reader ARGS``
    (``env``: extra environment such as the bridge token; ``clock``: the session's clock)."""
    kwargs = {"clock": clock} if clock is not None else {}
    return ReaderClient(list(reader_args), interpreter=python, env=env or None,
                        silence_restart=SILENCE_RESTART_S if silence_restart is None else silence_restart,
                        **kwargs).start()


def client_header(client, timeout: float = HELLO_TIMEOUT_S) -> TakeHeader:
    """The take header from the reader's hello; ``ReaderError`` with the reader's own words otherwise."""
    done = (client_mod.FAILED, client_mod.ENDED, client_mod.STOPPED, client_mod.CLOSED)
    client.wait_for(lambda c: c.header is not None or c.status in done, timeout)
    if client.header is None:
        tail = "; ".join(client.stderr_tail[-3:])
        why = client.last_error or tail or f"no hello within {timeout:.0f} s"
        raise ReaderError(f"the reader did not start: {why}")
    return client.header


def client_info(client) -> dict:
    """``status``, ``last_error``, ``dropped``, ``restarts`` and the receive latency, from the client."""
    stats = client.stats()
    stats["dropped"] = stats.get("dropped", 0) + stats.get("overflow", 0)
    stats["reader_status"] = dict(getattr(client, "reader_status", None) or {})
    return stats


def client_watchdog(client) -> float:
    """Seconds the running reader has been silent (the client restarts it past its limit)."""
    check = getattr(client, "check_watchdog", None)
    return float(check()) if callable(check) else 0.0


def client_failed(client) -> bool:
    """Whether the reader is gone for good (incompatible, refused to run) rather than restarting."""
    return client.status == client_mod.FAILED


# ---------------------------------------------------------------- devices


def list_devices() -> list[dict]:
    """Plugged-in sensors as dicts ``{name, source, missing: [what the user must install or fix]}``.

    When USB cannot be scanned at all, one entry named "USB scan" says why.
    """
    scan = devices.scan_devices()
    out = [{"name": d.name, "source": d.source, "missing": [str(m) for m in d.missing]} for d in scan.devices]
    if scan.usb_problem:
        out.append({"name": "USB scan", "source": None, "missing": [scan.usb_problem]})
    return out


__all__ = ["HELLO_TIMEOUT_S", "start_client", "client_header", "client_info", "client_watchdog", "client_failed", "list_devices"]
