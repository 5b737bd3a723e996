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
wrong type or a value out of range is an error reply naming the field, never a crash.
Everything is non-blocking: :meth:`CommandServer.poll` is called from the loop in the
slack of a cycle and handles at most ``max_per_poll`` requests. The socket has mode 0600
(or 0660 with a group); nothing listens on a network address.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.control.references import ReferenceSpec
from firmware_py.core.config import ConfigError, build, rng
from firmware_py.daemon.telemetry import bind_unix_listener, encode_line, remove_socket_file

__all__ = ["CommandServer", "DisarmRequest", "FollowRequest", "GotoRequest", "RearmRequest",
           "Request", "RequestError", "StatusRequest", "StopRequest", "parse_request",
           "send_request"]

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


Request = (GotoRequest | FollowRequest | StopRequest | StatusRequest | RearmRequest
           | DisarmRequest)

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
        raise RequestError(f"request is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise RequestError("request must be a JSON object")
    cmd = doc.get("cmd")
    if not isinstance(cmd, str) or cmd not in _KINDS:
        raise RequestError(f"cmd: {cmd!r} is not allowed; choose one of {sorted(_KINDS)}")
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


class _Client:
    __slots__ = ("sock", "buf")

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = b""


class CommandServer:
    """Non-blocking request server. ``handler(request) -> dict`` gives the reply fields
    (``ok`` is added); it may raise :class:`RequestError` or ``ConfigError`` for an error
    reply. Any other exception is logged and answered as an internal error.

    Attributes (counters): ``requests``, ``errors``, ``dropped`` (clients closed for
    overlong lines or unsendable replies).
    """

    def __init__(self, path: Path | str, handler: Handler, group: str = "",
                 max_clients: int = 8, max_line: int = 4096, max_per_poll: int = 4) -> None:
        self.path = Path(path)
        self.handler = handler
        self.group = group
        self.max_clients = max_clients
        self.max_line = max_line
        self.max_per_poll = max_per_poll
        self._listener: socket.socket | None = None
        self._clients: list[_Client] = []
        self.requests = 0
        self.errors = 0
        self.dropped = 0

    def open(self) -> None:
        if self._listener is None:
            self._listener = bind_unix_listener(self.path, self.group)
            log.info("commands on %s", self.path)

    def close(self) -> None:
        for c in self._clients:
            with contextlib.suppress(OSError):
                c.sock.close()
        self._clients.clear()
        if self._listener is not None:
            with contextlib.suppress(OSError):
                self._listener.close()
            self._listener = None
            remove_socket_file(self.path)

    def __enter__(self) -> CommandServer:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def clients(self) -> int:
        return len(self._clients)

    def _accept(self) -> None:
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
                self._reply_once(sock, {"ok": False, "error": "too many clients"})
                sock.close()
                continue
            sock.setblocking(False)
            self._clients.append(_Client(sock))

    @staticmethod
    def _reply_once(sock: socket.socket, reply: dict[str, Any]) -> bool:
        try:
            data = encode_line(reply)
            return sock.send(data, socket.MSG_DONTWAIT) == len(data)
        except OSError:
            return False

    def _drop(self, c: _Client) -> None:
        with contextlib.suppress(ValueError):
            self._clients.remove(c)
        with contextlib.suppress(OSError):
            c.sock.close()

    def poll(self) -> int:
        """Accept, read and answer without blocking; returns the requests handled."""
        if self._listener is None:
            return 0
        self._accept()
        handled = 0
        for c in list(self._clients):
            if handled >= self.max_per_poll:
                break
            try:
                chunk: bytes | None = c.sock.recv(self.max_line + 1)
            except (BlockingIOError, InterruptedError):
                chunk = None
            except OSError:
                self._drop(c)
                continue
            closed = chunk == b""
            if chunk:
                c.buf += chunk
            elif closed and c.buf.strip():
                c.buf += b"\n"  # a last request without its newline
            alive = True
            while alive and b"\n" in c.buf and handled < self.max_per_poll:
                line, c.buf = c.buf.split(b"\n", 1)
                if not line.strip():
                    continue
                handled += 1
                if len(line) > self.max_line:
                    reply: dict[str, Any] = {
                        "ok": False, "error": f"request longer than {self.max_line} bytes"}
                    self.requests += 1
                    self.errors += 1
                else:
                    reply = self._answer(line)
                if not self._reply_once(c.sock, reply):
                    self.dropped += 1
                    self._drop(c)
                    alive = False
            if not alive:
                continue
            if b"\n" not in c.buf and len(c.buf) > self.max_line:
                self._reply_once(c.sock, {"ok": False,
                                          "error": f"request longer than {self.max_line} bytes"})
                self.requests += 1
                self.errors += 1
                self.dropped += 1
                self._drop(c)
            elif closed and b"\n" not in c.buf:
                self._drop(c)
        return handled

    def _answer(self, line: bytes) -> dict[str, Any]:
        self.requests += 1
        try:
            req = parse_request(line)
            reply = dict(self.handler(req))
        except RequestError as exc:
            self.errors += 1
            return {"ok": False, "error": str(exc)}
        except ConfigError as exc:
            self.errors += 1
            return {"ok": False, "error": f"{exc.key or exc.source}: {exc.message}"}
        except Exception as exc:  # noqa: BLE001 - a request must never kill the daemon
            self.errors += 1
            log.exception("command handler failed")
            return {"ok": False, "error": f"internal error: {type(exc).__name__}: {exc}"}
        reply.setdefault("ok", True)
        return reply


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
