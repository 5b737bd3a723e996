"""Telemetry publisher and command socket on real Unix sockets: readers attach and leave,
a stalled reader is dropped without ever blocking the publisher; request validation;
socket modes."""

from __future__ import annotations

import grp
import json
import math
import os
import shutil
import socket
import stat
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from firmware_py.daemon.command_socket import (
    CommandServer,
    FollowRequest,
    GotoRequest,
    Request,
    RequestError,
    StatusRequest,
    StopRequest,
    parse_request,
    send_request,
)
from firmware_py.daemon.telemetry import (
    TelemetryPublisher,
    TelemetryReader,
    bind_unix_listener,
    encode_line,
    jsonable,
)


@pytest.fixture
def sock_dir(tmp_path: Path) -> Iterator[Path]:
    """tmp_path when short enough for a socket path, else a short folder removed after."""
    if len(str(tmp_path)) < 80:
        yield tmp_path
        return
    d = Path(tempfile.mkdtemp(prefix="rbft-", dir="/tmp"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)


_REST: dict[int, bytes] = {}


def connect(path: Path, rcvbuf: int | None = None) -> socket.socket:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    if rcvbuf:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf)
    s.connect(str(path))
    _REST.pop(s.fileno(), None)
    return s


def drain(s: socket.socket) -> list[dict[str, Any]]:
    """Every complete line available now (non-blocking; partial lines kept for later)."""
    s.setblocking(False)
    data = b""
    while True:
        try:
            chunk = s.recv(1 << 20)
        except BlockingIOError:
            break
        if not chunk:
            break
        data += chunk
    buf = _REST.pop(s.fileno(), b"") + data
    *lines, rest = buf.split(b"\n")
    _REST[s.fileno()] = rest
    return [json.loads(line) for line in lines if line]


def snapshot(i: int, pad: int = 0) -> dict[str, Any]:
    return {"seq": i, "state": "RUNNING", "nan": math.nan, "pad": "x" * pad}


def mode_of(path: Path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


# --------------------------------------------------------------------------- telemetry


def test_socket_mode_0600_and_removed_on_close(sock_dir: Path) -> None:
    path = sock_dir / "t.sock"
    with TelemetryPublisher(path) as pub:
        assert stat.S_ISSOCK(os.lstat(path).st_mode)
        assert mode_of(path) == 0o600
        assert pub.readers == 0
    assert not path.exists()


def test_socket_group_mode_0660(sock_dir: Path) -> None:
    group = grp.getgrgid(os.getgid()).gr_name
    path = sock_dir / "g.sock"
    with TelemetryPublisher(path, group=group):
        assert mode_of(path) == 0o660
        assert os.lstat(path).st_gid == os.getgid()
    with pytest.raises(ValueError, match="no such group"):
        bind_unix_listener(sock_dir / "x.sock", group="no-such-group-rbfbot")


def test_new_socket_dir_is_private(sock_dir: Path) -> None:
    path = sock_dir / "private" / "t.sock"
    with TelemetryPublisher(path):
        assert mode_of(path.parent) == 0o700


def test_stale_socket_replaced_live_one_refused(sock_dir: Path) -> None:
    path = sock_dir / "t.sock"
    stale = bind_unix_listener(path)
    stale.close()  # the file stays behind, nobody listens: stale
    assert path.exists()
    with TelemetryPublisher(path):
        with pytest.raises(OSError, match="in use"):
            bind_unix_listener(path)
    other = sock_dir / "file"
    other.write_text("not a socket")
    with pytest.raises(OSError, match="not a socket"):
        bind_unix_listener(other)
    assert other.read_text() == "not a socket"


def test_two_readers_one_leaves_one_stalls_publisher_never_blocks(sock_dir: Path) -> None:
    path = sock_dir / "t.sock"
    with TelemetryPublisher(path, sndbuf_bytes=8192) as pub:
        pub.publish(snapshot(0))
        active = connect(path)
        leaver = connect(path)
        staller = connect(path, rcvbuf=4096)  # attaches and never reads
        pub.accept()
        assert pub.readers == 3
        # a new reader gets the latest snapshot at once
        assert drain(active)[-1]["seq"] == 0
        assert drain(leaver)[-1]["seq"] == 0
        pub.publish(snapshot(1))
        assert [s["seq"] for s in drain(active)] == [1]
        assert drain(leaver)[-1]["seq"] == 1
        leaver.close()
        worst = 0.0
        got: list[int] = []
        for i in range(2, 400):
            t = time.perf_counter()
            pub.publish(snapshot(i, pad=1000))
            worst = max(worst, time.perf_counter() - t)
            got += [s["seq"] for s in drain(active)]
        # never blocked on the stalled reader: a blocking send to it would never return,
        # so any finite bound separates the two; 1 s leaves a loaded machine its slack
        assert worst < 1.0
        assert pub.left == 1
        assert pub.dropped_slow == 1
        assert pub.readers == 1
        assert got == list(range(2, 400))  # the active reader lost nothing
        assert pub.stats()["readers"] == 1
        # the stalled reader's stream ends cleanly after what it was given
        staller.setblocking(True)
        staller.settimeout(2.0)
        data = b""
        while chunk := staller.recv(1 << 16):
            data += chunk
        lines = [json.loads(x) for x in data.split(b"\n") if x]
        assert lines and all(x["state"] == "RUNNING" for x in lines)
        staller.close()
        active.close()


def test_reader_client_reads_latest(sock_dir: Path) -> None:
    path = sock_dir / "t.sock"
    with TelemetryPublisher(path) as pub:
        pub.publish(snapshot(7))
        with TelemetryReader(path) as reader:
            reader.connect(1.0)
            pub.accept()
            for i in (8, 9, 10):
                pub.publish(snapshot(i))
            snap = reader.latest(1.0)
            assert snap is not None and snap["seq"] == 10
            assert snap["nan"] is None
            assert reader.read(0.05) is None  # nothing more: times out, does not block
    with pytest.raises(FileNotFoundError):
        TelemetryReader(sock_dir / "none.sock").connect(0.1)


def test_reader_sees_daemon_going_away(sock_dir: Path) -> None:
    path = sock_dir / "t.sock"
    pub = TelemetryPublisher(path)
    pub.open()
    reader = TelemetryReader(path)
    reader.connect(1.0)
    pub.accept()
    pub.close()
    with pytest.raises(ConnectionError):
        reader.read(1.0)
    assert not reader.connected


def test_jsonable_lines() -> None:
    import numpy as np

    doc = {"a": (1, 2.5, math.inf), "b": np.float64(1.5), "c": np.arange(2), "d": None}
    assert jsonable(doc) == {"a": [1, 2.5, None], "b": 1.5, "c": [0, 1], "d": None}
    line = encode_line({"x": math.nan})
    assert line == b'{"x":null}\n'


# --------------------------------------------------------------------------- requests


@pytest.mark.parametrize("line,expected", [
    ('{"cmd": "goto", "x": 1, "y": -2.5}', GotoRequest(x=1.0, y=-2.5)),
    ('{"cmd": "follow", "scenario": "lemniscate"}', FollowRequest(scenario="lemniscate")),
    ('{"cmd": "stop"}', StopRequest()),
    ('{"cmd": "status"}', StatusRequest()),
])
def test_parse_valid_requests(line: str, expected: Request) -> None:
    assert parse_request(line) == expected


def test_parse_follow_reference() -> None:
    req = parse_request('{"cmd": "follow", "reference": {"kind": "circle", "amplitude_m": 0.5}}')
    assert isinstance(req, FollowRequest)
    assert req.reference is not None and req.reference.kind == "circle"


@pytest.mark.parametrize("line,needle", [
    ("not json", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    ('{"x": 1}', "cmd"),
    ('{"cmd": "selfdestruct"}', "'selfdestruct' is not allowed"),
    ('{"cmd": "goto", "x": 1}', "goto: y: required"),
    ('{"cmd": "goto", "x": 1, "y": 2, "speed": 3}', "goto: speed: unknown key"),
    ('{"cmd": "goto", "x": 1e9, "y": 2}', "goto: x: 1000000000.0 is out of range"),
    ('{"cmd": "goto", "x": "one", "y": 2}', "goto: x: must be a number"),
    ('{"cmd": "goto", "x": NaN, "y": 2}', "finite"),
    ('{"cmd": "follow"}', "exactly one"),
    ('{"cmd": "follow", "scenario": "a", "reference": {"kind": "setpoint"}}', "exactly one"),
    ('{"cmd": "follow", "reference": {"kind": "circle", "radius": 1}}', "reference.radius"),
    ('{"cmd": "follow", "reference": {"kind": "spiral"}}', "reference.kind"),
    ('{"cmd": "stop", "now": true}', "stop: now: unknown key"),
])
def test_parse_invalid_requests(line: str, needle: str) -> None:
    with pytest.raises(RequestError, match=None) as e:
        parse_request(line)
    assert needle in str(e.value)


def replies_of(c: socket.socket, srv: CommandServer, n: int,
               timeout_s: float = 5.0) -> list[dict[str, Any]]:
    """Poll the server (as the loop does) until ``n`` replies arrived on ``c``."""
    got: list[dict[str, Any]] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < deadline:
        srv.poll()
        got += drain(c)
        time.sleep(0.005)
    return got


def test_command_server_replies_in_order_and_never_crashes(sock_dir: Path) -> None:
    seen: list[Request] = []
    threads: set[str] = set()

    def handler(req: Request) -> dict[str, Any]:
        seen.append(req)
        threads.add(threading.current_thread().name)
        if isinstance(req, StopRequest):
            raise RuntimeError("boom")
        return {"echo": type(req).__name__}

    path = sock_dir / "c.sock"
    with CommandServer(path, handler, max_line=256) as srv:
        assert mode_of(path) == 0o600
        c = connect(path)
        c.sendall(b'{"cmd": "goto", "x": 1, "y": 2}\n{"cmd": "goto", "x": 1}\n'
                  b'{"cmd": "stop"}\n\n{"cmd": "status"}')  # the last one has no newline yet
        replies = replies_of(c, srv, 3)
        assert replies[0] == {"echo": "GotoRequest", "ok": True}
        assert replies[1]["ok"] is False and "goto: y: required" in replies[1]["error"]
        assert replies[2] == {"ok": False, "error": "internal error: RuntimeError"}
        c.sendall(b"\n")
        assert replies_of(c, srv, 1) == [{"echo": "StatusRequest", "ok": True}]
        assert [type(r).__name__ for r in seen] == ["GotoRequest", "StopRequest",
                                                    "StatusRequest"]
        assert threads == {threading.current_thread().name}  # the handler: the poller's
        # an overlong line: error reply, client dropped, server fine
        c.sendall(b"x" * 600)
        c.settimeout(2.0)
        data = c.recv(4096)
        assert b"longer than 256 bytes" in data
        deadline = time.monotonic() + 2.0
        while srv.clients and time.monotonic() < deadline:
            time.sleep(0.01)
        assert srv.clients == 0
        c.close()
        # a client that connects and leaves without a word
        connect(path).close()
        time.sleep(0.1)
        assert srv.clients == 0
        # poll with an idle client does not block
        idle = connect(path)
        t = time.perf_counter()
        for _ in range(100):
            srv.poll()
        assert time.perf_counter() - t < 2.0  # a blocking read would wait for ever
        idle.close()
        assert srv.errors >= 2


def test_command_server_limits(sock_dir: Path) -> None:
    """Deep JSON, huge numbers, floods, idle clients that would lock others out."""
    path = sock_dir / "c.sock"
    with CommandServer(path, lambda req: {"echo": type(req).__name__}, max_clients=3,
                       rate_per_s=20.0, evict_idle_s=0.2, idle_timeout_s=1.0) as srv:
        c = connect(path)
        c.sendall(b"[" * 2000 + b"\n")
        c.sendall(b'{"cmd": "goto", "x": 1' + b"0" * 400 + b', "y": 0}\n')
        r = replies_of(c, srv, 2)
        assert "nested too deeply" in r[0]["error"]
        assert r[1]["ok"] is False and "out of range" in r[1]["error"]
        # a flood: beyond the burst, refused; the loop handled only what was allowed
        c.sendall(b'{"cmd": "status"}\n' * 100)
        r = replies_of(c, srv, 100)
        ok = sum(1 for x in r if x.get("ok"))
        assert 15 <= ok <= 30 and all("too many requests" in x["error"] for x in r
                                      if not x.get("ok"))
        # idle clients do not lock a new one out: the idlest is evicted
        idle = [connect(path) for _ in range(2)]
        time.sleep(0.3)
        late = connect(path)
        late.sendall(b'{"cmd": "status"}\n')
        assert replies_of(late, srv, 1) == [{"echo": "StatusRequest", "ok": True}]
        assert srv.clients <= 3
        # and idle ones are closed after idle_timeout_s
        time.sleep(1.3)
        assert srv.clients == 0
        for s in (c, late, *idle):
            s.close()


def test_send_request_client(sock_dir: Path) -> None:
    import threading

    path = sock_dir / "c.sock"
    srv = CommandServer(path, lambda req: {"got": type(req).__name__})
    srv.open()
    stop = threading.Event()

    def serve() -> None:
        while not stop.is_set():
            srv.poll()
            time.sleep(0.001)

    th = threading.Thread(target=serve)
    th.start()
    try:
        assert send_request(path, {"cmd": "status"}) == {"got": "StatusRequest", "ok": True}
        bad = send_request(path, {"cmd": "goto", "x": 0, "y": 0, "z": 1})
        assert bad["ok"] is False and "z" in bad["error"]
    finally:
        stop.set()
        th.join()
        srv.close()
    with pytest.raises(FileNotFoundError):
        send_request(path, {"cmd": "status"}, timeout_s=0.2)
