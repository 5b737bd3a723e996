"""`rbfbot monitor` in a real terminal (tmux) against a live daemon on the SIL CAN bus.

The pane is read with ``tmux capture-pane``: the live view shows the daemon's state, its
pid, both drives in closed loop and the torque bars; when the daemon stops the view says
so and waits; when a new daemon comes up on the same socket it reattaches to it.
Skips when tmux is not installed.
"""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from rig_common import live_children
from sil_daemon_rig import REPO, sil_daemon

pytestmark = [pytest.mark.skipif(shutil.which("tmux") is None, reason="tmux is not installed"),
              pytest.mark.subprocess]


class Tmux:
    """A private tmux server (its own socket) running one command in a pane of the size."""

    def __init__(self, command: str, size: tuple[int, int] = (120, 50)) -> None:
        self.name = f"rbfbot-test-{os.getpid()}"
        self._tmux("new-session", "-d", "-s", "mon", "-x", str(size[0]), "-y", str(size[1]),
                   command)

    def _tmux(self, *args: str) -> str:
        out = subprocess.run(["tmux", "-L", self.name, *args], capture_output=True, text=True,
                             timeout=10.0, check=True, cwd=REPO)
        return out.stdout

    def pane(self) -> str:
        return self._tmux("capture-pane", "-p", "-t", "mon")

    def wait_for(self, pred: Callable[[str], bool], what: str, timeout_s: float = 30.0) -> str:
        deadline = time.monotonic() + timeout_s
        while True:
            text = self.pane()
            if pred(text):
                return text
            assert time.monotonic() < deadline, f"pane never showed {what}:\n{text}"
            time.sleep(0.1)

    def close(self) -> None:
        subprocess.run(["tmux", "-L", self.name, "kill-server"], capture_output=True,
                       timeout=10.0)


def test_monitor_in_tmux_follows_and_reattaches(short_dir: Path) -> None:
    before = live_children()
    sockets = {"telemetry_socket": str(short_dir / "t.sock"),
               "command_socket": str(short_dir / "c.sock")}
    # without COLUMNS/LINES from the environment, which rich would obey over the pane size
    monitor = (f"env -u COLUMNS -u LINES {shlex.quote(sys.executable)} "
               f"-m firmware_py.cli.daemon monitor --socket "
               f"{shlex.quote(sockets['telemetry_socket'])}")
    tmux = Tmux(monitor)
    try:
        tmux.wait_for(lambda t: "waiting" in t or "connecting" in t, "the waiting view")
        with sil_daemon(short_dir, tag="a", clock="wall", **sockets) as run:
            text = tmux.wait_for(lambda t: "RUNNING" in t and "CLOSED_LOOP" in t,
                                 "RUNNING with both drives in closed loop")
            assert f"pid {run.proc.pid}" in text
            assert "right" in text and "left" in text and "Nm" in text
            assert "lockstep" in text and "500 Hz" in text
            first_pid = run.proc.pid
            assert run.stop() == 0
        tmux.wait_for(lambda t: "went away" in t or "waiting" in t, "the daemon going away")
        with sil_daemon(short_dir, tag="b", clock="wall", **sockets) as run:
            text = tmux.wait_for(lambda t: f"pid {run.proc.pid}" in t and "RUNNING" in t,
                                 "the new daemon")
            assert f"pid {first_pid}" not in text
            assert run.stop() == 0
    finally:
        tmux.close()
    assert live_children() <= before


@pytest.mark.parametrize("size", [(80, 24), (160, 50)], ids=["80x24", "160x50"])
def test_monitor_fits_the_terminal(short_dir: Path, size: tuple[int, int]) -> None:
    """State first; at 80x24 everything a user needs, nothing cut at the bottom; 160x50 adds
    the trends. The daemon is then disarmed on command: the monitor shows SAFE_STOP and why
    within a telemetry period or so."""
    from firmware_py.daemon.command_socket import send_request

    sockets = {"telemetry_socket": str(short_dir / "t.sock"),
               "command_socket": str(short_dir / "c.sock")}
    monitor = (f"env -u COLUMNS -u LINES {shlex.quote(sys.executable)} "
               f"-m firmware_py.cli.daemon monitor --socket "
               f"{shlex.quote(sockets['telemetry_socket'])}")
    with sil_daemon(short_dir, tag="a", clock="wall", **sockets) as run:
        tmux = Tmux(monitor, size)
        try:
            text = tmux.wait_for(lambda t: "RUNNING" in t and "learn" in t, "the full view")
            lines = text.splitlines()
            assert len(lines) <= size[1]
            assert "RUNNING" in lines[1]
            for label in ("loop", "right", "left", "CLOSED_LOOP", "error", "torque",
                          "limit", "weight norm", "Hz"):
                assert label in text, (label, text)
            assert ("last 60 s" in text) == (size == (160, 50)), text
            assert send_request(run.command, {"cmd": "disarm"}, 5.0)["ok"] is True
            text = tmux.wait_for(lambda t: "SAFE_STOP" in t and "rearm" in t,
                                 "SAFE_STOP and the hint", 10.0)
            assert "SAFE_STOP" in text.splitlines()[1]
        finally:
            tmux.close()
        assert run.stop() == 0
