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
    """A private tmux server (its own socket) running one command in a 120x50 pane."""

    def __init__(self, command: str) -> None:
        self.name = f"rbfbot-test-{os.getpid()}"
        self._tmux("new-session", "-d", "-s", "mon", "-x", "120", "-y", "50", command)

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
