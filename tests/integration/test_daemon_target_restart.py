"""The README recipe with a restarted target: `rbfbot sim --start-bus-server` (a free port,
announced in the runtime dir) and `rbfbot run --config sil` (``channel: auto``). The target
is SIGKILLed: the daemon stops the robot and keeps answering; a new target announces a
new bus: the daemon follows it, and `rbfbot ctl rearm` brings the robot back to RUNNING,
with the odometry reset (the new target's encoders start again)."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from firmware_py.daemon.command_socket import send_request
from firmware_py.daemon.monitor import fetch_snapshot

pytestmark = [pytest.mark.subprocess, pytest.mark.timeout(150)]


def _target(env: dict[str, str], folder: Path, tag: str) -> subprocess.Popen[bytes]:
    log = open(folder / f"sim-{tag}.log", "wb")  # noqa: SIM115 - closed by the process's end
    return subprocess.Popen([sys.executable, "-m", "sim_target.main", "--bus", "can",
                             "--scenario", "lemniscate_short", "--rate-hz", "500",
                             "--start-bus-server"], stdout=log, stderr=subprocess.STDOUT,
                            stdin=subprocess.DEVNULL, env=env, cwd=folder)


def _wait(pred: Any, what: str, log: Path, timeout_s: float = 40.0) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {what}:\n{log.read_text()[-4000:]}")


def test_a_restarted_target_is_followed_and_rearm_resumes(
        short_dir: Path, children: list[subprocess.Popen[bytes]]) -> None:
    env = {**os.environ, "XDG_RUNTIME_DIR": str(short_dir)}
    runtime = short_dir / "rbfbot"
    announced = runtime / "bus-channel"
    children.append(_target(env, short_dir, "1"))
    first = _wait(lambda: announced.exists() and announced.read_text().strip(),
                  "the first bus", short_dir / "sim-1.log")
    assert re.fullmatch(r"ws://127\.0\.0\.1:\d+/", first), first  # a port of its own
    dlog = short_dir / "daemon.log"
    with open(dlog, "wb") as out:
        daemon = subprocess.Popen([sys.executable, "-m", "firmware_py.cli.main", "run",
                                   "--config", "sil"], stdout=out, stderr=subprocess.STDOUT,
                                  stdin=subprocess.DEVNULL, env=env, cwd=short_dir)
    children.insert(0, daemon)  # reaped last (after the targets) by the fixture
    tel = runtime / "telemetry.sock"

    def state() -> str | None:
        snap = fetch_snapshot(tel, 2.0)
        return None if snap is None else snap["state"]

    _wait(lambda: state() == "RUNNING", "RUNNING", dlog)
    children[1].send_signal(signal.SIGKILL)  # the first target (and its bus server) die
    children[1].wait(10)
    _wait(lambda: state() in ("FAULT", "SAFE_STOP"), "the fault", dlog)
    children.append(_target(env, short_dir, "2"))
    second = _wait(lambda: (announced.exists() and announced.read_text().strip() != first
                            and announced.read_text().strip()), "the second bus",
                   short_dir / "sim-2.log")
    _wait(lambda: "transport moved" in dlog.read_text() and second in dlog.read_text(),
          "the daemon to follow the new bus", dlog)
    cmd = runtime / "command.sock"
    reply = _wait(lambda: (r := send_request(cmd, {"cmd": "rearm"}, 5.0)).get("ok") and r,
                  "a successful rearm", dlog)
    assert reply["state"] == "RUNNING"
    _wait(lambda: (s := fetch_snapshot(tel, 2.0)) and s["state"] == "RUNNING" and s,
                 "RUNNING again", dlog)
    assert "odometry reset" in dlog.read_text()
    daemon.send_signal(signal.SIGTERM)
    assert daemon.wait(30) == 0, dlog.read_text()[-3000:]
    text = dlog.read_text()
    assert "Traceback" not in text and "Exception ignored" not in text, text[-3000:]
