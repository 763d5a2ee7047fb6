"""The TCP bridge: serve any source's stream to other machines, and the ``tcp`` source that consumes it.

On the machine with the sensor: ``python -m kinect_retarget.reader --source kinect2 --serve
0.0.0.0:7400 --token SECRET`` (127.0.0.1 unless a host is given). A client connects, sends
``{"type": "auth", "token": …}`` as its first line and then receives the reader's protocol
lines (``hello`` first, then ``frame``/``status``/``error``). A wrong or missing token is
refused, logged and disconnected; tokens are compared in constant time. Every client has a
bounded queue: a slow client loses its own oldest frames (counted), never stalls the others
or the source. Lines are limited to ``protocol.MAX_LINE_BYTES`` in both directions.

On the Blender machine: ``--source tcp --connect HOST:7400 --token SECRET``.
"""

from __future__ import annotations

import argparse
import collections
import hmac
import ipaddress
import logging
import socket
import threading
from typing import Iterator

from ...core.skeleton import Frame, TakeHeader, joint_set
from ...errors import ConfigError, DeviceError, ReaderError
from ...io import jsonsafe
from ...io.krec import frame_from_dict
from .. import protocol
from .base import Source

log = logging.getLogger("kinect_retarget.reader.bridge")

AUTH_TIMEOUT_S = 5.0
SEND_TIMEOUT_S = 10.0
"""A client that accepts no data for this long is disconnected (its queue already drops frames)."""
QUEUE_FRAMES = 64
SEND_BUFFER_BYTES = 256 * 1024
"""Kernel send buffer per client: small, so a slow link's backlog sits in our counted, dropping
queue rather than in megabytes of kernel buffer that only add latency."""
MAX_AUTH_BYTES = 4096
LISTEN_BACKLOG = 128
"""Connections the kernel queues before ``accept``; a burst of more waits for a retry (1 s and up)."""
MAX_UNAUTHENTICATED = 64
"""Connections still owing their auth line; more at once are closed at once (counted in ``busy``)."""
MAX_CLIENTS = 64
"""Authenticated clients served at once; one more is refused with a ``busy`` error."""


def parse_endpoint(spec: str, *, default_host: str = "127.0.0.1", option: str = "--serve") -> tuple[str, int]:
    """``(host, port)`` from ``"PORT"``, ``"HOST:PORT"`` or ``"[IPv6]:PORT"``; ``ConfigError`` otherwise."""
    spec = spec.strip()
    host, sep, port_text = spec.rpartition(":")
    if not sep:
        host, port_text = default_host, spec
    host = host.strip("[]") or default_host
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"{option} {spec!r}: expected [HOST:]PORT, e.g. 127.0.0.1:7400") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"{option} {spec!r}: port must be 0..65535")
    return host, port


def _check_token(token: str | None, option: str) -> str:
    if not token:
        raise ConfigError(f"{option} needs --token SECRET (or KINECT_RETARGET_TOKEN): "
                          "the bridge never serves or connects without one")
    return token


class _BridgeClient:
    """One accepted connection: a bounded queue of encoded lines and the thread that sends them."""

    def __init__(self, sock: socket.socket, address, max_lines: int):
        self.sock = sock
        self.address = f"{address[0]}:{address[1]}"
        self.queue: collections.deque[bytes] = collections.deque()
        self.max_lines = max_lines
        self.ready = threading.Condition()
        self.closed = False
        self.sent = 0
        self.dropped = 0

    def offer(self, data: bytes) -> None:
        with self.ready:
            if self.closed:
                return
            if len(self.queue) >= self.max_lines:
                self.queue.popleft()
                self.dropped += 1
            self.queue.append(data)
            self.ready.notify()

    def close(self) -> None:
        with self.ready:
            self.closed = True
            self.ready.notify_all()
        try:
            self.sock.shutdown(socket.SHUT_RDWR)
        except OSError:
            pass
        try:
            self.sock.close()
        except OSError:
            pass


class BridgeServer:
    """Serves the reader's protocol lines to authenticated TCP clients."""

    def __init__(self, host: str, port: int, token: str, *, queue_frames: int = QUEUE_FRAMES,
                 send_timeout: float = SEND_TIMEOUT_S):
        self.host, self.port = host, port
        self._token = token.encode("utf-8")
        self.queue_frames = queue_frames
        self.send_timeout = send_timeout
        self._hello: bytes | None = None
        self._clients: list[_BridgeClient] = []
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self._listener: socket.socket | None = None
        self.refused = 0
        self.accepted = 0
        self.too_long = 0
        self.busy = 0
        self.failed = 0
        self._authenticating = 0

    @classmethod
    def from_spec(cls, spec: str, token: str | None) -> "BridgeServer":
        host, port = parse_endpoint(spec, option="--serve")
        return cls(host, port, _check_token(token, "--serve"))

    def start(self, hello: dict) -> None:
        """Bind, listen and accept in the background; ``hello`` is sent first to every client."""
        self._hello = protocol.encode(hello)
        try:
            infos = socket.getaddrinfo(self.host, self.port, type=socket.SOCK_STREAM)
            family = infos[0][0]
            listener = socket.socket(family, socket.SOCK_STREAM)
            listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            listener.bind((self.host, self.port))
            listener.listen(LISTEN_BACKLOG)
        except OSError as e:
            raise DeviceError(f"--serve {self.host}:{self.port}: cannot listen ({e.strerror or e})") from None
        self._listener = listener
        self.port = listener.getsockname()[1]
        log.info("bridge serving on %s:%d (token required)", self.host, self.port)
        if not _is_loopback(self.host) and len(self._token) < 16:
            log.warning("bridge: serving the network with a %d-character token; use 16 or more random "
                        "characters (python -c \"import secrets; print(secrets.token_urlsafe())\")", len(self._token))
        threading.Thread(target=self._accept_loop, name="bridge-accept", daemon=True).start()

    def broadcast(self, message: dict) -> None:
        """Queue one message for every authenticated client; never blocks on a client."""
        try:
            data = protocol.encode(message)
        except protocol.ProtocolError as e:
            self.too_long += 1
            log.warning("bridge: not sent: %s", e)
            return
        with self._lock:
            clients = list(self._clients)
        for client in clients:
            client.offer(data)

    def stats(self) -> dict:
        with self._lock:
            clients = [{"address": c.address, "sent": c.sent, "dropped": c.dropped} for c in self._clients]
        return {"port": self.port, "accepted": self.accepted, "refused": self.refused, "busy": self.busy,
                "failed": self.failed, "clients": clients}

    def close(self) -> None:
        self._closed.set()
        if self._listener is not None:
            for action in (lambda: self._listener.shutdown(socket.SHUT_RDWR), self._listener.close):
                try:
                    action()
                except OSError:
                    pass
        with self._lock:
            clients, self._clients = self._clients, []
        for c in clients:
            c.close()

    # ---------------------------------------------------------------- threads

    def _accept_loop(self) -> None:
        listener = self._listener
        listener.settimeout(1.0)  # shutdown() wakes accept() on Linux; the timeout covers the others
        while not self._closed.is_set():
            try:
                sock, address = listener.accept()
            except socket.timeout:
                continue
            except OSError as e:
                if self._closed.is_set() or e.errno is None:
                    return
                log.warning("bridge: accept failed (%s); going on", e)  # EMFILE, ECONNABORTED: transient
                self._closed.wait(0.05)
                continue
            with self._lock:
                full = self._authenticating >= MAX_UNAUTHENTICATED
                if not full:
                    self._authenticating += 1
            if full:
                self.busy += 1
                _close_quietly(sock)
                continue
            try:
                threading.Thread(target=self._serve_client_safely, args=(sock, address), name="bridge-client",
                                 daemon=True).start()
            except RuntimeError:  # no thread to be had: this client waits for a retry
                with self._lock:
                    self._authenticating -= 1
                self.busy += 1
                _close_quietly(sock)

    def _serve_client_safely(self, sock: socket.socket, address) -> None:
        """The last resort around one connection: whatever happens, it is closed and counted."""
        try:
            self._serve_client(sock, address)
        except Exception as e:
            self.failed += 1
            log.warning("bridge: client %s failed (%s: %s); closed", address, type(e).__name__, e)
            _close_quietly(sock)

    def _authenticate(self, sock: socket.socket, who: str) -> bool:
        sock.settimeout(AUTH_TIMEOUT_S)
        try:
            line = _read_line(sock, MAX_AUTH_BYTES)
        except (OSError, socket.timeout):
            line = None
        given, why = b"", "no token sent"
        if line:
            try:
                obj = jsonsafe.loads(line)
            except jsonsafe.JSONRejected as e:
                obj, why = None, f"bad auth line ({e})"
            if isinstance(obj, dict) and isinstance(obj.get("token"), str):
                given = obj["token"].encode("utf-8", errors="surrogatepass")
        if given and hmac.compare_digest(given, self._token):
            return True
        self.refused += 1
        log.warning("bridge: refused client %s: %s", who, "wrong token" if given else why)
        try:
            sock.sendall(protocol.encode(protocol.error_message("token refused", kind="AuthError", fatal=True)))
        except OSError:
            pass
        return False

    def _serve_client(self, sock: socket.socket, address) -> None:
        client = _BridgeClient(sock, address, self.queue_frames)
        try:
            ok = self._authenticate(sock, client.address)
        finally:
            with self._lock:
                self._authenticating -= 1
        if not ok or self._closed.is_set():
            client.close()
            return
        with self._lock:
            full = len(self._clients) >= MAX_CLIENTS
        if full:
            self.busy += 1
            log.warning("bridge: refused client %s: %d clients already", client.address, MAX_CLIENTS)
            try:
                sock.sendall(protocol.encode(protocol.error_message(
                    f"the bridge serves {MAX_CLIENTS} clients already", kind="BusyError", fatal=True)))
            except OSError:
                pass
            client.close()
            return
        self.accepted += 1
        log.info("bridge: client %s connected", client.address)
        sock.settimeout(self.send_timeout)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SEND_BUFFER_BYTES)
        except OSError:
            pass
        client.offer(self._hello)
        with self._lock:
            self._clients.append(client)
        try:
            while True:
                with client.ready:
                    while not client.queue and not client.closed:
                        client.ready.wait()
                    if client.closed:
                        return
                    data = client.queue.popleft()
                sock.sendall(data)
                client.sent += 1
        except (OSError, socket.timeout) as e:
            log.info("bridge: client %s gone (%s)", client.address, e)
        finally:
            with self._lock:
                if client in self._clients:
                    self._clients.remove(client)
            client.close()


def _close_quietly(sock: socket.socket) -> None:
    try:
        sock.close()
    except OSError:
        pass


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _read_line(sock: socket.socket, limit: int) -> bytes | None:
    """Bytes up to and including the first newline, and nothing after it (peeked first, then read)."""
    buf = bytearray()
    while len(buf) <= limit:
        chunk = sock.recv(min(4096, limit + 1 - len(buf)), socket.MSG_PEEK)
        if not chunk:
            return None
        newline = chunk.find(b"\n")
        data = sock.recv(newline + 1 if newline >= 0 else len(chunk))
        if not data:
            return None
        buf += data
        if newline >= 0 and buf.endswith(b"\n"):
            return bytes(buf)
    return None


class TcpSource(Source):
    """Frames from another machine's reader bridge (``--serve``), re-emitted as if local."""

    name = "tcp"

    @classmethod
    def add_arguments(cls, parser) -> None:
        parser.add_argument("--connect", required=True, metavar="HOST:PORT",
                            help="the bridge to read from (the other reader's --serve)")
        parser.add_argument("--connect-timeout", type=float, default=5.0, help="seconds to wait for the bridge")

    def __init__(self, args: argparse.Namespace):
        super().__init__(args)
        self.host, self.port = parse_endpoint(args.connect, option="--connect")
        self.token = _check_token(getattr(args, "token", None), "--source tcp")
        self.timeout = float(args.connect_timeout)
        self._sock: socket.socket | None = None
        self._stream = None
        self._closed = threading.Event()
        self._n_joints = 0
        self.counts = {"frames": 0, "bad_frames": 0, "bad_lines": 0, "rejected": 0}

    @property
    def where(self) -> str:
        return f"{self.host}:{self.port}"

    def open(self) -> TakeHeader:
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout)
        except OSError as e:
            # ReaderError, not DeviceError: the reader exits 1 and the client keeps retrying with
            # back-off, so a sensor machine that boots later is picked up by itself.
            raise ReaderError(f"cannot reach the bridge at {self.where} ({e.strerror or e}); "
                              "is the other reader running with --serve?") from None
        self._sock = sock
        try:
            sock.sendall(protocol.encode({"type": "auth", "token": self.token, "protocol": protocol.PROTOCOL_VERSION}))
            self._stream = sock.makefile("rb")
            first = self._stream.readline(protocol.MAX_LINE_BYTES + 1)
        except OSError as e:
            raise ReaderError(f"the bridge at {self.where} dropped the connection ({e})") from None
        if not first:
            raise ReaderError(f"the bridge at {self.where} closed the connection before its hello")
        try:
            message = protocol.decode(first)
        except protocol.ProtocolError as e:
            raise DeviceError(f"the bridge at {self.where} does not speak the reader protocol: {e}") from None
        if message["type"] == "error":
            raise DeviceError(f"the bridge at {self.where} refused us: {message.get('message')} "
                              "(check --token)")
        if message["type"] != "hello":
            raise DeviceError(f"the bridge at {self.where} sent {message['type']!r} before its hello")
        try:
            header = protocol.header_from_hello(message)
        except protocol.ProtocolError as e:
            raise DeviceError(f"the bridge at {self.where}: {e}") from None
        sock.settimeout(None)
        header.meta = {**(header.meta or {}), "bridge": self.where}
        self._n_joints = len(joint_set(header.joint_set))
        return header

    def frames(self) -> Iterator[Frame]:
        limit = protocol.MAX_LINE_BYTES
        while not self._closed.is_set():
            try:
                raw = self._stream.readline(limit + 1)
            except (OSError, ValueError):
                raw = b""
            if self._closed.is_set():
                return
            if not raw:
                raise ReaderError(f"the bridge at {self.where} closed the connection")
            if len(raw) > limit and not raw.endswith(b"\n"):
                raise ReaderError(f"the bridge at {self.where} sent a line longer than {limit} bytes")
            try:
                message = protocol.decode(raw)
                kind = message["type"]
                frame = frame_from_dict(message, self._n_joints) if kind == "frame" else None
            except protocol.ProtocolError as e:
                self.counts["bad_lines"] += 1
                self.counts["rejected"] += 1
                log.warning("bridge %s: %s", self.where, e)
                continue
            except ValueError as e:
                self.counts["bad_frames"] += 1
                self.counts["rejected"] += 1
                log.warning("bridge %s: bad frame: %s", self.where, e)
                continue
            except Exception as e:  # whatever one line does, it is one rejected line
                self.counts["rejected"] += 1
                log.warning("bridge %s: line rejected (%s: %s)", self.where, type(e).__name__, e)
                continue
            if frame is not None:
                self.counts["frames"] += 1
                yield frame
            elif kind == "status" and message.get("state") == "ended":
                return
            elif kind == "error" and message.get("fatal"):
                raise ReaderError(f"the reader behind the bridge at {self.where} failed: {message.get('message')}")

    def stats(self) -> dict:
        return dict(self.counts)

    def close(self) -> None:
        self._closed.set()
        if self._sock is not None:
            try:
                self._sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                self._sock.close()
            except OSError:
                pass


SOURCE = TcpSource
