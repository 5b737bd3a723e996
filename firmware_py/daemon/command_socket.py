"""Command socket of the control daemon: one JSON request per line on a Unix stream socket.

Requests (each a JSON object on one line)::

    {"cmd": "goto", "x": 1.0, "y": 2.0}                  drive to the point (m), then hold
    {"cmd": "follow", "scenario": "lemniscate"}          follow a scenario's reference
    {"cmd": "follow", "reference": {"kind": "circle", "centre": [0, 0], "amplitude_m": 1}}
    {"cmd": "stop"}                                       stop moving: hold the current pose
    {"cmd": "rearm"}                                      leave FAULT / SAFE_STOP: arm again
    {"cmd": "rearm", "pose": [0.0, 0.0, 90.0]}            ... restarting odometry there
    {"cmd": "disarm"}                                     zero torque, IDLE, SAFE_STOP
    {"cmd": "status"}                                     the current telemetry snapshot

Each request gets one JSON line back: ``{"ok": true, ...}`` or ``{"ok": false, "error":
"..."}``, with the daemon's ``state``; a motion command in a state that cannot move, or a
re-arm whose cause is not gone, is ``"ok": false`` with the reason. Requests are validated
like configuration files (:func:`firmware_py.core.config.build`): an unknown field, a
wrong type or a value out of range is an error reply naming the field, never a crash. A
thread of its own serves the socket (see :class:`CommandServer`); the loop only runs the
handler of at most ``max_per_poll`` ready requests per :meth:`CommandServer.poll`. The
socket has mode 0600 (or 0660 with a group); nothing listens on a network address.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import select
import socket
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.control.reference_spec import ReferenceSpec
from firmware_py.core.config import ConfigError, build, rng, short
from firmware_py.daemon.telemetry import bind_unix_listener, encode_line, remove_socket_file

__all__ = ["CommandServer", "DisarmRequest", "FollowRequest", "GotoRequest", "ReadyFollow",
           "RearmRequest", "Request", "RequestError", "StatusRequest", "StopRequest",
           "parse_request", "send_request"]

log = logging.getLogger("rbfbot.command")

SOURCE = "<request>"
#: Goal coordinates are limited to +-this, m.
MAX_COORD_M = 1e4


class RequestError(ValueError):
    """A request line is not valid; the message is sent back as the error reply."""


@dataclass(frozen=True, slots=True)
class GotoRequest:
    """Drive to (x, y) in m (world frame) with the positioning law, then hold there."""

    x: float = field(metadata=rng(-MAX_COORD_M, MAX_COORD_M))
    y: float = field(metadata=rng(-MAX_COORD_M, MAX_COORD_M))


@dataclass(frozen=True, slots=True)
class FollowRequest:
    """Follow a scenario's reference (by name) or an explicit reference; time restarts."""

    scenario: str = ""
    reference: ReferenceSpec | None = None

    def validate(self, source: str, prefix: str) -> None:
        if bool(self.scenario) == (self.reference is not None):
            raise ConfigError(source, "scenario", "give exactly one of 'scenario' and "
                                                  "'reference'")
        if self.reference is not None:
            self.reference.validate(source, "reference")


@dataclass(frozen=True, slots=True)
class StopRequest:
    """Stop moving and hold the current pose (the drives stay armed)."""


@dataclass(frozen=True, slots=True)
class StatusRequest:
    """Reply with the current status snapshot."""


@dataclass(frozen=True, slots=True)
class RearmRequest:
    """Leave FAULT or SAFE_STOP and arm again, when the cause is gone; ``pose`` (x m, y m,
    theta deg) restarts the odometry there (default: the start pose, and only after an
    encoder discontinuity)."""

    pose: tuple[float, float, float] | None = None

    def validate(self, source: str, prefix: str) -> None:
        for i, v in enumerate(self.pose or ()):
            lim = MAX_COORD_M if i < 2 else 3600.0
            if not (math.isfinite(v) and -lim <= v <= lim):
                raise ConfigError(source, f"pose[{i}]", f"{v!r} is out of range; allowed "
                                                        f"[{-lim:g}, {lim:g}]")


@dataclass(frozen=True, slots=True)
class DisarmRequest:
    """Zero torque, IDLE, SAFE_STOP, without a fault (``rearm`` arms again)."""


@dataclass(frozen=True, slots=True)
class ReadyFollow:
    """A ``follow`` of a scenario, loaded off the loop (by the server's ``prepare``): the
    loop receives a ready reference, never a file name. Not a request clients can send."""

    reference: ReferenceSpec
    kinematic: str
    name: str


Request = (GotoRequest | FollowRequest | StopRequest | StatusRequest | RearmRequest
           | DisarmRequest | ReadyFollow)

_KINDS: dict[str, type] = {"goto": GotoRequest, "follow": FollowRequest, "stop": StopRequest,
                           "status": StatusRequest, "rearm": RearmRequest,
                           "disarm": DisarmRequest}


def parse_request(line: bytes | str) -> Request:
    """Decode and validate one request line.

    Raises:
        RequestError: not JSON, not an object, unknown ``cmd``, or a field is unknown,
            missing, of the wrong type or out of range.
    """
    try:
        text = line.decode("utf-8") if isinstance(line, bytes) else line
        doc = json.loads(text)
    except (UnicodeDecodeError, ValueError) as exc:
        raise RequestError(f"request is not valid JSON: {str(exc)[:80]}") from None
    except RecursionError:
        raise RequestError("request is not valid JSON: nested too deeply") from None
    if not isinstance(doc, dict):
        raise RequestError("request must be a JSON object")
    cmd = doc.get("cmd")
    if not isinstance(cmd, str) or cmd not in _KINDS:
        raise RequestError(f"cmd: {short(cmd)} is not allowed; choose one of {sorted(_KINDS)}")
    fields = {k: v for k, v in doc.items() if k != "cmd"}
    try:
        if cmd == "follow" and isinstance(fields.get("reference"), dict):
            # Built on its own first, so an error names the nested key (reference.xyz).
            build(ReferenceSpec, fields["reference"], SOURCE, "reference")
        return build(_KINDS[cmd], fields, SOURCE)
    except ConfigError as exc:
        raise RequestError(f"{cmd}: {exc.key}: {exc.message}" if exc.key
                           else f"{cmd}: {exc.message}") from None


Handler = Callable[[Request], dict[str, Any]]
#: Off-loop preparation of a valid request (e.g. a ``follow`` by scenario name loaded into
#: a ready reference); may raise :class:`RequestError`.
Preparer = Callable[[Request], Request]


class _Client:
    """One connection: its input buffer, its replies in request order, its rate budget."""

    __slots__ = ("sock", "buf", "slots", "out", "last_s", "tokens", "closing")

    def __init__(self, sock: socket.socket, now: float, burst: float) -> None:
        self.sock = sock
        self.buf = b""
        #: One entry per request, in order: the reply once known, else None.
        self.slots: deque[list[dict[str, Any] | None]] = deque()
        self.out = b""
        self.last_s = now
        self.tokens = burst
        self.closing = False


class CommandServer:
    """The command socket, served by a thread of its own (``rbfbot-commands``).

    The thread accepts clients, reads and splits lines, parses and validates them
    (:func:`parse_request`), prepares them (``prepare``, e.g. file reading for ``follow``)
    and answers errors itself; valid requests wait in a bounded queue for :meth:`poll`,
    which the control loop calls in its slack: there ``handler(request) -> dict`` runs (it
    may touch the loop's state) and its reply goes back to the thread, which sends the
    replies of each client in the order of its requests. So the loop never blocks on a
    socket, a file or a parser, and a request costs it only the handler.

    Limits: ``max_line`` bytes per request (longer: an error reply, the client dropped),
    ``rate_per_s`` requests per second per client (a burst of as many; beyond: an error
    reply), ``idle_timeout_s`` without a request (closed), ``max_clients`` at once (a new
    client evicts the one idle the longest, if it has been idle ``evict_idle_s``; else it is
    refused), ``max_queue`` requests waiting for the loop (beyond: "busy").

    Attributes (counters): ``requests``, ``errors``, ``dropped`` (clients closed for
    overlong lines, unsendable replies, idleness or eviction).
    """

    def __init__(self, path: Path | str, handler: Handler, group: str = "",
                 max_clients: int = 8, max_line: int = 4096, max_per_poll: int = 4,
                 prepare: Preparer | None = None, rate_per_s: float = 50.0,
                 idle_timeout_s: float = 60.0, evict_idle_s: float = 1.0,
                 max_queue: int = 32) -> None:
        self.path = Path(path)
        self.handler = handler
        self.prepare = prepare
        self.group = group
        self.max_clients = max_clients
        self.max_line = max_line
        self.max_per_poll = max_per_poll
        self.rate_per_s = rate_per_s
        self.idle_timeout_s = idle_timeout_s
        self.evict_idle_s = evict_idle_s
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        # Requests the server thread parsed, waiting for the loop: only that thread
        # appends and only the loop pops (deque operations are atomic), so the loop can
        # look without a lock, and without an exception when there is nothing.
        self._inbox: deque[tuple[_Client, list[dict[str, Any] | None], Request]] = deque()
        self.max_queue = max_queue
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = -1, -1
        self.requests = 0
        self.errors = 0
        self.dropped = 0

    # ------------------------------------------------------------------ life

    def open(self) -> None:
        if self._listener is not None:
            return
        self._listener = bind_unix_listener(self.path, self.group)
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        os.set_blocking(self._wake_w, False)
        self._stop.clear()
        self._thread = threading.Thread(target=self._serve, name="rbfbot-commands",
                                        daemon=True)
        self._thread.start()
        log.info("commands on %s", self.path)

    def close(self) -> None:
        if self._thread is not None:
            self._stop.set()
            self._wake()
            self._thread.join(5.0)
            self._thread = None
        for c in self._clients:
            with contextlib.suppress(OSError):
                c.sock.close()
        self._clients.clear()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
            remove_socket_file(self.path)
        for fd in (self._wake_r, self._wake_w):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._wake_r = self._wake_w = -1

    def __enter__(self) -> CommandServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def clients(self) -> int:
        return len(self._clients)

    # ------------------------------------------------------------------ the loop's side

    def poll(self) -> int:
        """Run the handler for up to ``max_per_poll`` waiting requests (in the caller's
        thread, which owns the state the handler touches); returns how many."""
        inbox = self._inbox
        if not inbox:
            return 0
        handled = 0
        while handled < self.max_per_poll and inbox:
            _client, slot, req = inbox.popleft()
            handled += 1
            slot[0] = self._run_handler(req)
        self._wake()
        return handled

    def _run_handler(self, req: Request) -> dict[str, Any]:
        try:
            reply = dict(self.handler(req))
        except RequestError as exc:
            self._count_error()
            return {"ok": False, "error": str(exc)}
        except ConfigError as exc:
            self._count_error()
            return {"ok": False, "error": f"{exc.key or 'request'}: {exc.message}"}
        except Exception as exc:  # noqa: BLE001 - a request must never kill the daemon
            self._count_error()
            log.exception("command handler failed")
            return {"ok": False, "error": f"internal error: {type(exc).__name__}"}
        reply.setdefault("ok", True)
        return reply

    def _count_error(self) -> None:
        with self._lock:
            self.errors += 1

    def _wake(self) -> None:
        if self._wake_w >= 0:
            with contextlib.suppress(OSError):
                os.write(self._wake_w, b"x")

    # ------------------------------------------------------------------ the thread's side

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                self._serve_once(0.05)
            except Exception:  # noqa: BLE001 - the thread must outlive any one client
                log.exception("command socket: unexpected error")
                time.sleep(0.05)

    def _serve_once(self, timeout_s: float) -> None:
        assert self._listener is not None
        rd = [self._listener, self._wake_r, *(c.sock for c in self._clients)]
        wr = [c.sock for c in self._clients if c.out or (c.slots and c.slots[0][0])]
        readable, writable, _ = select.select(rd, wr, [], timeout_s)
        now = time.monotonic()
        if self._wake_r in readable:
            with contextlib.suppress(OSError):
                os.read(self._wake_r, 4096)
        if self._listener in readable:
            self._accept(now)
        by_sock = {c.sock: c for c in self._clients}
        for s in readable:
            c = by_sock.get(s)
            if c is not None:
                self._read(c, now)
        for c in list(self._clients):
            self._flush(c)
            if c.closing and not c.out and not c.slots:
                self._drop(c)
            elif now - c.last_s > self.idle_timeout_s and not c.slots:
                self.dropped += 1
                self._drop(c)

    def _accept(self, now: float) -> None:
        assert self._listener is not None
        while True:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError as exc:
                log.warning("command accept failed: %s", exc)
                return
            if len(self._clients) >= self.max_clients:
                idlest = min(self._clients, key=lambda c: c.last_s)
                if now - idlest.last_s >= self.evict_idle_s and not idlest.slots:
                    self.dropped += 1
                    self._send_now(idlest.sock, {"ok": False, "error": "closed: idle, and "
                                                 "another client needed the place"})
                    self._drop(idlest)
                else:
                    self._send_now(sock, {"ok": False, "error": "too many clients"})
                    sock.close()
                    continue
            sock.setblocking(False)
            self._clients.append(_Client(sock, now, max(1.0, self.rate_per_s)))

    def _read(self, c: _Client, now: float) -> None:
        try:
            chunk = c.sock.recv(self.max_line + 1)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            self._drop(c)
            return
        if not chunk:
            if c.buf.strip():
                self._line(c, c.buf, now)  # a last request without its newline
            c.buf = b""
            c.closing = True
            return
        c.buf += chunk
        while b"\n" in c.buf and not c.closing:
            line, c.buf = c.buf.split(b"\n", 1)
            if line.strip():
                self._line(c, line, now)
        if len(c.buf) > self.max_line:
            self._error(c, f"request longer than {self.max_line} bytes")
            c.buf = b""
            c.closing = True
            self.dropped += 1

    def _line(self, c: _Client, line: bytes, now: float) -> None:
        with self._lock:
            self.requests += 1
        c.tokens = min(max(1.0, self.rate_per_s),
                       c.tokens + (now - c.last_s) * self.rate_per_s)
        c.last_s = now
        if len(line) > self.max_line:
            self._error(c, f"request longer than {self.max_line} bytes")
            return
        if c.tokens < 1.0:
            self._error(c, f"too many requests: at most {self.rate_per_s:g} per second")
            return
        c.tokens -= 1.0
        try:
            req = parse_request(line)
            if self.prepare is not None:
                req = self.prepare(req)
        except RequestError as exc:
            self._error(c, str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - a bad request must not stop the thread
            log.warning("command preparation failed: %s", type(exc).__name__)
            self._error(c, f"internal error: {type(exc).__name__}")
            return
        if 0 < self.max_queue <= len(self._inbox):
            self._error(c, "busy: too many requests waiting for the control loop")
            return
        slot: list[dict[str, Any] | None] = [None]
        self._inbox.append((c, slot, req))
        c.slots.append(slot)

    def _error(self, c: _Client, message: str) -> None:
        self._count_error()
        c.slots.append([{"ok": False, "error": message}])

    def _flush(self, c: _Client) -> None:
        while c.slots and c.slots[0][0] is not None:
            c.out += encode_line(c.slots.popleft()[0])
        if not c.out:
            return
        try:
            n = c.sock.send(c.out, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            self.dropped += 1
            self._drop(c)
            return
        c.out = c.out[n:]
        if len(c.out) > 1 << 20:  # a client that does not read its replies
            self.dropped += 1
            self._drop(c)

    @staticmethod
    def _send_now(sock: socket.socket, reply: dict[str, Any]) -> None:
        with contextlib.suppress(OSError):
            sock.send(encode_line(reply), socket.MSG_DONTWAIT)

    def _drop(self, c: _Client) -> None:
        with contextlib.suppress(ValueError):
            self._clients.remove(c)
        with contextlib.suppress(OSError):
            c.sock.close()


def send_request(path: Path | str, request: dict[str, Any], timeout_s: float = 2.0
                 ) -> dict[str, Any]:
    """Client side: send one request, return the reply.

    Raises:
        OSError: no daemon at ``path`` (FileNotFoundError, ConnectionRefusedError) or no
            reply within ``timeout_s`` (TimeoutError).
        ValueError: the reply is not a JSON object.
    """
    deadline = time.monotonic() + timeout_s
    with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
        sock.settimeout(timeout_s)
        sock.connect(str(path))
        sock.sendall((json.dumps(request) + "\n").encode("utf-8"))
        buf = b""
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise TimeoutError(f"no reply from {path} within {timeout_s} s")
            sock.settimeout(left)
            chunk = sock.recv(65536)
            if not chunk:
                raise ConnectionError(f"{path} closed the connection without a reply")
            buf += chunk
    doc = json.loads(buf.split(b"\n", 1)[0].decode("utf-8"))
    if not isinstance(doc, dict):
        raise ValueError("reply is not a JSON object")
    return doc
