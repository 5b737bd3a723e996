"""Test rig: the control daemon (`rbfbot run`) as a real process against a SIL target
process over the cross-process virtual CAN bus (python-can-remote), all reaped on exit.

Used by tests/test_daemon_sil.py and tests/test_monitor_tmux.py. Every file lives in a
short folder of the test (Unix socket paths hold 107 bytes).
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np

from firmware_py.daemon.loop import RUN_LOG_COLUMNS, STATE_CODES, read_run_log
from firmware_py.daemon.monitor import fetch_snapshot
from firmware_py.sil import harness as sil
from firmware_py.sil.harness import log_tail
from hal.odrive import can_codec as codec

REPO = Path(__file__).resolve().parents[2]
RATE_HZ = 500.0
DT = 1.0 / RATE_HZ
SCENARIO = "lemniscate_short"


@dataclass
class DaemonRun:
    """One daemon process and its files."""

    folder: Path
    tag: str
    proc: subprocess.Popen
    target: Any  # firmware_py.sil.harness.SilTarget
    cfg: dict[str, Any]
    returncode: int | None = field(default=None)

    @property
    def telemetry(self) -> Path:
        return Path(self.cfg["telemetry_socket"])

    @property
    def command(self) -> Path:
        return Path(self.cfg["command_socket"])

    @property
    def log_path(self) -> Path:
        return self.folder / f"daemon-{self.tag}.log"

    def log(self) -> str:
        return log_tail(self.log_path, 400)

    def snapshot(self, timeout_s: float = 10.0) -> dict[str, Any]:
        snap = fetch_snapshot(self.telemetry, timeout_s)
        assert snap is not None, f"no telemetry from the daemon:\n{self.log()}"
        return snap

    def wait_for(self, pred: Any, what: str, timeout_s: float = 60.0) -> dict[str, Any]:
        """Poll telemetry until ``pred(snapshot)``; the last snapshot."""
        deadline = time.monotonic() + timeout_s
        while True:
            assert self.proc.poll() is None, f"daemon exited {self.proc.returncode}:\n{self.log()}"
            snap = fetch_snapshot(self.telemetry, 2.0)
            if snap is not None and pred(snap):
                return snap
            assert time.monotonic() < deadline, f"timed out waiting for {what}:\n{self.log()}"
            time.sleep(0.05)

    def run_log_rows(self) -> int:
        """Rows written to the run log so far (flushed in chunks)."""
        path = Path(self.cfg["run_log"])
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            return 0
        if b"\n" not in data:
            return 0
        body = len(data) - data.index(b"\n") - 1
        return body // (8 * len(RUN_LOG_COLUMNS))

    def wait_rows(self, rows: int, timeout_s: float = 120.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.run_log_rows() < rows:
            assert self.proc.poll() is None, f"daemon exited {self.proc.returncode}:\n{self.log()}"
            assert time.monotonic() < deadline, f"run log stuck at {self.run_log_rows()} rows"
            time.sleep(0.05)

    def stop(self, sig: int = signal.SIGTERM, timeout_s: float = 30.0) -> int:
        """Signal the daemon and wait for its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        self.returncode = self.proc.wait(timeout_s)
        return self.returncode

    def run_log(self) -> tuple[dict[str, Any], np.ndarray]:
        return read_run_log(self.cfg["run_log"])

    def states(self) -> list[str]:
        _, rows = self.run_log()
        return [STATE_CODES[int(s)] for s in rows[:, -1]]

    def can_frames(self) -> list[tuple[can.Message, int, object]]:
        """The daemon's CAN log (python-can candump format), decoded: (frame, node, msg)."""
        out = []
        for m in can.LogReader(self.cfg["can_log"]):
            node, msg = codec.decode(m.arbitration_id, bytes(m.data), m.is_remote_frame)
            out.append((m, node, msg))
        return out


@contextlib.contextmanager
def sil_daemon(folder: Path, *, tag: str = "a", timing: str = "lockstep",
               clock: str = "simulated", faults: tuple[str, ...] = (),
               scenario: str = SCENARIO, rate_hz: float = RATE_HZ,
               **extra: Any) -> Iterator[DaemonRun]:
    """:func:`firmware_py.sil.harness.sil_daemon` with the test's helpers around it."""
    with sil.sil_daemon(folder, tag=tag, scenario=scenario, rate_hz=rate_hz, timing=timing,
                        clock=clock, faults=faults, **extra) as d:
        yield DaemonRun(folder, tag, d.proc, d.target, d.cfg)


def torque_cycles(frames: list[tuple[can.Message, int, object]], node_ids: tuple[int, int]
                  ) -> list[dict[str, Any]]:
    """Group the host's frames of a lockstep run by cycle (ended by its SYNC): per cycle the
    torques per node, whether IDLE was requested, and the SYNC sequence number."""
    cycles: list[dict[str, Any]] = []
    cur: dict[str, Any] = {"tau": {}, "idle": set(), "seq": None}
    for m, node, msg in frames:
        if m.is_rx:
            continue
        if isinstance(msg, codec.SetInputTorque):
            cur["tau"][node] = msg.torque_nm  # the last one: the loop's write
        elif isinstance(msg, codec.SetAxisState) and msg.requested_state == codec.AxisState.IDLE:
            cur["idle"].add(node)
        elif isinstance(msg, codec.Sync):
            cur["seq"] = msg.seq
            cycles.append(cur)
            cur = {"tau": {}, "idle": set(), "seq": None}
    if cur["tau"] or cur["idle"]:
        cycles.append(cur)
    return cycles
