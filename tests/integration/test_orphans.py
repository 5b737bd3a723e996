"""A killed parent leaves no child behind: the bus server of ``rbfbot sim
--start-bus-server`` and everything ``rbfbot sil`` starts die with it, even on SIGKILL."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hal.can_remote_server import free_port

pytestmark = [pytest.mark.subprocess, pytest.mark.timeout(90)]


def descendants(pid: int) -> set[int]:
    """Pids of ``pid``'s live descendants (Linux /proc)."""
    out: set[int] = set()
    todo = [pid]
    while todo:
        p = todo.pop()
        try:
            tasks = os.listdir(f"/proc/{p}/task")
        except FileNotFoundError:
            continue
        for task in tasks:
            try:
                with open(f"/proc/{p}/task/{task}/children") as f:
                    kids = {int(x) for x in f.read().split()}
            except FileNotFoundError:
                continue
            todo += list(kids - out)
            out |= kids
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ")[-1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def kill_and_check(proc: subprocess.Popen, want: int, timeout_s: float = 30.0) -> None:
    """Wait for ``want`` descendants, SIGKILL the parent, and see every one of them go."""
    deadline = time.monotonic() + timeout_s
    kids: set[int] = set()
    while time.monotonic() < deadline:
        kids = descendants(proc.pid)
        if len(kids) >= want:
            break
        assert proc.poll() is None, f"exited {proc.returncode}"
        time.sleep(0.1)
    assert len(kids) >= want, kids
    proc.kill()
    proc.wait(10.0)
    deadline = time.monotonic() + 10.0
    while any(alive(k) for k in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [k for k in kids if alive(k)]
    for k in left:  # do not leave them to the next test either
        os.kill(k, signal.SIGKILL)
    assert not left, f"children outlived their SIGKILLed parent: {left}"


def test_sim_with_bus_server_sigkill(tmp_path: Path) -> None:
    port = free_port()
    with open(tmp_path / "sim.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "sim_target.main", "--bus", "can",
                                 "--scenario", "lemniscate_short", "--start-bus-server",
                                 "--channel", f"ws://127.0.0.1:{port}/"],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
        try:
            kill_and_check(proc, 1)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def test_rbfbot_sil_sigkill(tmp_path: Path) -> None:
    with open(tmp_path / "sil.log", "wb") as log:
        proc = subprocess.Popen([sys.executable, "-m", "firmware_py.cli.main", "sil", "--bus",
                                 "can", "--scenario", "lemniscate", "--out",
                                 str(tmp_path / "out")],
                                stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                cwd=tmp_path)
        try:
            kill_and_check(proc, 2)  # the bus server and the SIL target
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()


def _paper(tmp_path: Path, log: object) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "firmware_py.cli.main", "paper", "--no-plot",
                             "--out", str(tmp_path / "out")], stdout=log,
                            stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=tmp_path)


def test_rbfbot_paper_sigkill_takes_its_worker(tmp_path: Path,
                                               children: list[subprocess.Popen]) -> None:
    """Rows 8 and 9 run in a spawned worker: it dies with a SIGKILLed paper run."""
    with open(tmp_path / "paper.log", "wb") as log:
        children.append(proc := _paper(tmp_path, log))
        kill_and_check(proc, 1)


def test_rbfbot_paper_ctrl_c_exits_130_with_one_line(tmp_path: Path,
                                                    children: list[subprocess.Popen]) -> None:
    with open(tmp_path / "paper.log", "wb") as log:
        children.append(proc := _paper(tmp_path, log))
        deadline = time.monotonic() + 30.0
        while not descendants(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        kids = descendants(proc.pid)
        assert kids, "the worker never started"
        time.sleep(1.0)  # well inside the run
        proc.send_signal(signal.SIGINT)
        assert proc.wait(30.0) == 130
        deadline = time.monotonic() + 10.0
        while any(alive(k) for k in kids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [k for k in kids if alive(k)]
    text = (tmp_path / "paper.log").read_text()
    assert "paper: interrupted" in text and "Traceback" not in text, text
