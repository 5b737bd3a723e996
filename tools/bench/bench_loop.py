"""`make bench`, loop timing: how late the daemon's loop wakes, beside the machine's limit.

For each rate (500 Hz and 1 kHz) and each scheduler (normal, then SCHED_FIFO where the
system grants it), in one run and one after the other:

* **cyclictest** (rt-tests) at the same interval and policy: the machine's limit for a
  thread that sleeps on absolute deadlines (``clock_nanosleep``) and does nothing else;
* **python-can's cyclic sender** (``bus.send_periodic`` on a ``virtual`` bus): the Python
  peer. Its send times are read on the receiving side (the ``virtual`` bus stamps each frame
  when it is sent) and compared with its own grid (``t0 + k * period``, as it keeps it);
* **the daemon's loop** (:class:`~firmware_py.daemon.loop.ControlDaemon`, the loop of
  ``rbfbot run``, with its scheduler, safety supervisor, sockets and gc in slack) over each
  backend: ``inprocess`` (the plant in the loop's process, on the wall clock), ``can``
  (cross-process virtual CAN: a python-can-remote bus server and the SIL target as child
  processes) and ``serial`` (a pty to the SIL target child).

Each measured process is a child of its own (``--worker``), so that SCHED_FIFO applies to
it alone. The daemon's wake-up latency is ``CycleInfo.late_s`` of its scheduler (the time
``wait_next`` returned minus the cycle's deadline), read after every cycle; its overrun rate
is the scheduler's own count (cycles whose work ended after the next deadline). For the two
peers, which have no work, an overrun is a wake-up one period late or more. The daemon's
safety limits on overruns, missed deadlines, long periods and stale feedback are widened to
50 ms (as in :mod:`bench_daemon`) so that a run goes on and is measured; every row still says
the state the daemon ended in and why. The clock does not spin (``spin_us: 0``, like
cyclictest; the shipped daemon files spin the last 200 us: ``--spin-us``).

Run: ``python -m tools.bench.bench_loop [--seconds S] [--out DIR] [--quick]``
(``--quick``: 0.5 s per row at 500 Hz only, to prove it works; the figures then mean
nothing). Writes ``loop.json`` into ``--out`` (default ``out/bench``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from firmware_py.core.jsonable import jsonable
from firmware_py.core.processes import die_with_parent

__all__ = ["BACKENDS", "cyclictest_row", "daemon_row", "frame_bits", "machine_info", "main",
           "send_periodic_row", "stop_on_sigterm"]

BACKENDS = ("inprocess", "can", "serial")
CYCLICTEST = "cyclictest"
CYCLICTEST_MISSING = "cyclictest not found (apt install rt-tests)"
#: SCHED_FIFO priority of the measured processes (the robot's daemon file uses 80).
FIFO_PRIORITY = 80
#: Safety limits of the timing rows, s (see the module doc).
WIDE_LIMIT_S = 0.05
#: How long a daemon worker may take to reach RUNNING, s.
START_TIMEOUT_S = 20.0


# --------------------------------------------------------------------------- figures


def frame_bits(dlc: int, remote: bool = False) -> int:
    """Bits on the wire of a classic CAN frame with an 11-bit identifier and ``dlc`` data
    bytes (none on the wire for a remote frame), with worst-case bit stuffing and the
    3-bit interframe space: ``47 + 8 n + floor((34 + 8 n - 1) / 4)`` (Davis et al., 2007);
    135 bits for 8 bytes, 55 for a remote frame."""
    n = 0 if remote else max(0, min(8, int(dlc)))
    return 47 + 8 * n + (34 + 8 * n - 1) // 4


def latency_figures(late_s: np.ndarray, period_s: float) -> dict[str, Any]:
    """median, p99, p99.9 and max of wake-up latencies (us), and how many were a period
    late or more."""
    if late_s.size == 0:
        return {"samples": 0, "median_us": None, "p99_us": None, "p999_us": None,
                "max_us": None, "late_by_a_period": 0}
    us = late_s * 1e6
    p50, p99, p999 = np.percentile(us, (50.0, 99.0, 99.9))
    return {"samples": int(us.size), "median_us": float(p50), "p99_us": float(p99),
            "p999_us": float(p999), "max_us": float(us.max()),
            "late_by_a_period": int(np.count_nonzero(late_s >= period_s))}


def _hist_percentile(hist: list[tuple[int, int]], total: int, q: float) -> float:
    """The ``q`` quantile (0..1) of a 1-us histogram (bucket, count), as the bucket that
    holds it (nan beyond the histogram: an overflow)."""
    want = q * total
    seen = 0
    for bucket, count in hist:
        seen += count
        if seen >= want:
            return float(bucket)
    return math.nan


# --------------------------------------------------------------------------- the machine


def fifo_granted(priority: int = FIFO_PRIORITY) -> tuple[bool, str]:
    """Whether this process may take SCHED_FIFO at ``priority`` (tried in a child, so this
    process keeps its own policy), and what the system said."""
    code = ("import os,sys\ntry:\n os.sched_setscheduler(0, os.SCHED_FIFO, "
            f"os.sched_param({int(priority)}))\nexcept Exception as e:\n print(e); sys.exit(1)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       timeout=30, stdin=subprocess.DEVNULL, preexec_fn=die_with_parent())
    return r.returncode == 0, (r.stdout + r.stderr).strip() or "granted"


def machine_info() -> dict[str, Any]:
    """Cores, kernel, CPU model, Python and whether SCHED_FIFO is granted."""
    model = ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    granted, why = fifo_granted()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (math.nan,) * 3
    return {"cores": os.cpu_count(), "kernel": platform.release(), "cpu": model,
            "python": platform.python_version(), "sched_fifo_granted": granted,
            "sched_fifo_detail": why, "loadavg_at_start": list(load),
            "cyclictest": shutil.which(CYCLICTEST)}


# --------------------------------------------------------------------------- cyclictest


def cyclictest_row(rate_hz: float, fifo: int, seconds: float, folder: Path,
                   exe: str | None = None) -> dict[str, Any]:
    """cyclictest at ``1/rate_hz``, one thread, SCHED_FIFO at ``fifo`` (0: SCHED_OTHER),
    for ``seconds``; its latency histogram (1 us buckets) read from its JSON file."""
    row: dict[str, Any] = {"kind": "cyclictest", "backend": "-", "rate_hz": rate_hz,
                           "sched": "fifo" if fifo else "normal", "fifo_priority": fifo}
    exe = exe if exe is not None else shutil.which(CYCLICTEST)
    if exe is None:
        return {**row, "ok": False, "error": CYCLICTEST_MISSING}
    interval_us = round(1e6 / rate_hz)
    loops = max(1, round(seconds * rate_hz))
    out = folder / f"cyclictest-{int(rate_hz)}-{fifo}.json"
    cmd = [exe, "-q", "-i", str(interval_us), "-l", str(loops), "-h", "100000",
           f"--histfile={folder / 'cyclictest-hist.txt'}", f"--json={out}"]
    cmd += ["--policy=fifo", "-p", str(fifo)] if fifo else ["--policy=other"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL,
                           timeout=seconds * 3 + 30, preexec_fn=die_with_parent())
    except (OSError, subprocess.TimeoutExpired) as exc:
        return {**row, "ok": False, "error": f"cyclictest failed: {exc}"}
    if r.returncode != 0 or not out.exists():
        return {**row, "ok": False,
                "error": f"cyclictest exited {r.returncode}: {(r.stderr or r.stdout).strip()}"}
    doc = json.loads(out.read_text())
    th = doc["thread"]["0"]
    hist = sorted((int(k), int(v)) for k, v in th["histogram"].items())
    total = int(th["cycles"])
    overrun = sum(c for b, c in hist if b >= interval_us)
    inside = sum(c for _, c in hist)
    overrun += total - inside  # overflows: beyond 100 ms
    return {**row, "ok": True, "command": " ".join(cmd[:1] + cmd[1:]),
            "fifo_granted": bool(fifo) and r.returncode == 0,
            "samples": total, "median_us": _hist_percentile(hist, total, 0.5),
            "p99_us": _hist_percentile(hist, total, 0.99),
            "p999_us": _hist_percentile(hist, total, 0.999), "max_us": float(th["max"]),
            "late_by_a_period": overrun, "overrun_pct": 100.0 * overrun / max(1, total),
            "state": "-", "why": "no daemon (the machine's limit)"}


# --------------------------------------------------------------------------- workers


def _set_fifo(priority: int) -> dict[str, list[str]]:
    from firmware_py.daemon.daemon_config import RealtimeOptions
    from firmware_py.daemon.realtime import apply_realtime

    return apply_realtime(RealtimeOptions(sched_fifo_priority=priority)).as_dict()


def _send_periodic_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """python-can's cyclic sender on a virtual bus, read back on a second bus."""
    import can

    report = _set_fifo(int(spec["fifo"]))  # before the sender's thread: it inherits it
    period = 1.0 / float(spec["rate_hz"])
    channel = f"rbfbot-bench-{os.getpid()}"
    with can.Bus(interface="virtual", channel=channel) as tx, \
            can.Bus(interface="virtual", channel=channel) as rx:
        msg = can.Message(arbitration_id=0x00C, data=bytes(4), is_extended_id=False)
        task = tx.send_periodic(msg, period)
        time.sleep(float(spec["seconds"]))
        task.stop()
        stamps = []
        while (m := rx.recv(0.0)) is not None:
            stamps.append(m.timestamp)
    ts = np.asarray(stamps, dtype=np.float64)
    late = ts - ts[0] - np.arange(ts.size) * period if ts.size else ts
    return {"realtime": report, "task": type(task).__name__, "frames": int(ts.size),
            **latency_figures(late, period)}


class _Counter:
    """Frames (and their worst-case bits) or bytes through one transport, counted only
    while ``on``; installed by wrapping the backend's own bus or port object."""

    def __init__(self) -> None:
        self.on = False
        self.frames_tx = self.frames_rx = 0
        self.bits = 0
        self.bytes_tx = self.bytes_rx = 0
        self._kinds: dict[tuple[str, int, int, bool], int] = {}

    def frame(self, msg: Any, direction: str) -> None:
        if not self.on or msg is None:
            return
        remote = bool(msg.is_remote_frame)
        if direction == "tx":
            self.frames_tx += 1
        else:
            self.frames_rx += 1
        self.bits += frame_bits(msg.dlc, remote)
        key = (direction, msg.arbitration_id, msg.dlc, remote)
        self._kinds[key] = self._kinds.get(key, 0) + 1

    def kinds(self) -> dict[str, int]:
        """Frames counted by direction, identifier, DLC and remote flag."""
        return {f"{d} 0x{a:03X} dlc {n}{' rtr' if r else ''}": c
                for (d, a, n, r), c in sorted(self._kinds.items())}

    def wrap_can(self, bus: Any) -> None:
        send, recv = bus.send, bus.recv

        def counted_send(msg: Any, timeout: float | None = None) -> None:
            send(msg, timeout)
            self.frame(msg, "tx")

        def counted_recv(timeout: float | None = None) -> Any:
            msg = recv(timeout)
            self.frame(msg, "rx")
            return msg

        bus.send, bus.recv = counted_send, counted_recv

    def wrap_serial(self, ser: Any) -> None:
        write, read = ser.write, ser.read

        def counted_write(data: bytes) -> int | None:
            n = write(data)
            if self.on:
                self.bytes_tx += len(data)
            return n

        def counted_read(size: int = 1) -> bytes:
            data = read(size)
            if self.on:
                self.bytes_rx += len(data)
            return data

        ser.write, ser.read = counted_write, counted_read


def _daemon_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """The daemon's loop over one backend, its wake-up latencies recorded cycle by cycle."""
    from firmware_py.daemon.daemon_config import load_daemon_config
    from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
    from firmware_py.daemon.realtime import GcInSlack, apply_realtime, freeze_gc, unfreeze_gc
    from firmware_py.daemon.safety import SafetyState
    from firmware_py.scenario.spec import load_scenario
    from firmware_py.sim.runner import make_inprocess
    from firmware_py.sim.scenario import load_sim_scenario
    from hal.bus_config import load_bus
    from hal.factory import open_drives

    cfg = load_daemon_config(spec["config"])
    res = resolve_for_daemon(cfg, load_scenario(cfg.scenario))
    counter = _Counter()
    connect_s, arm_s, bitrate = 3.0, 2.0, None
    if spec["backend"] == "inprocess":
        _, drives = make_inprocess(resolve_for_daemon(cfg, load_sim_scenario(cfg.scenario)))
        lockstep = True
    else:
        bus = dataclasses.replace(load_bus(cfg.bus), lockstep=False)
        connect_s, arm_s = bus.connect_timeout_s, bus.arm_timeout_s
        drives = open_drives(bus, res.period_s)
        lockstep = False
        if bus.transport == "can":
            bitrate = bus.can.bitrate
            counter.wrap_can(drives.bus)  # type: ignore[attr-defined]
        else:
            counter.wrap_serial(drives.ser)  # type: ignore[attr-defined]
    period = res.period_s
    seconds = float(spec["seconds"])
    lat = np.zeros(int(seconds / period * 1.5) + 1000, dtype=np.float64)
    rec = {"on": False, "n": 0}
    try:
        report = apply_realtime(cfg.realtime)
        d = ControlDaemon(cfg, drives, res, lockstep=lockstep, connect_timeout_s=connect_s,
                          arm_timeout_s=arm_s, bus_bitrate=bitrate)
        d.realtime_report = report.as_dict()
        wait_next: Callable[[], Any] = d.sched.wait_next

        def recorded_wait_next() -> Any:
            info = wait_next()
            if rec["on"] and rec["n"] < lat.shape[0]:
                lat[rec["n"]] = info.late_s
                rec["n"] += 1
            return info

        d.sched.wait_next = recorded_wait_next  # type: ignore[method-assign]
        freeze_gc()
        d.gc = GcInSlack(cfg.realtime.gc_slack_us * 1e-6)
        sup = d.supervisor
        try:
            d.start()
            deadline = time.monotonic() + START_TIMEOUT_S
            while (sup.state is not SafetyState.RUNNING and not d.done
                   and time.monotonic() < deadline):
                d.cycle()
            came_up = sup.state is SafetyState.RUNNING
            st = d.sched.stats
            c0, o0, m0 = st.cycles, st.overruns, st.missed
            f0 = sup.fault_count
            counter.on = rec["on"] = came_up
            t_begin = time.monotonic()
            t_end = t_begin + (seconds if came_up else 0.0)
            while not d.done and time.monotonic() < t_end:
                d.cycle()
            counter.on = rec["on"] = False
            window_s = time.monotonic() - t_begin
            cycles = st.cycles - c0
            snap = d.snapshot()
            last = sup.last_fault
            result: dict[str, Any] = {
                "realtime": d.realtime_report, "came_up": came_up, "window_s": window_s,
                "periods": window_s / period,
                "cycles": cycles, "overruns": st.overruns - o0, "missed": st.missed - m0,
                "overrun_pct": 100.0 * (st.overruns - o0) / max(1, cycles),
                "faults_in_window": sup.fault_count - f0,
                "state": sup.state.value, "state_reason": snap.get("state_reason", ""),
                "fault": last.as_dict() if last is not None else None,
                "connect_error": d.connect_error,
                "exec_s": st.exec.summary(), "drive_stats": snap["bus"],
                "frames_tx": counter.frames_tx, "frames_rx": counter.frames_rx,
                "frame_bits": counter.bits, "bytes_tx": counter.bytes_tx,
                "bytes_rx": counter.bytes_rx, "frame_kinds": counter.kinds(),
                **latency_figures(lat[: rec["n"]], period)}
            d.request_stop("bench done")
            stop_by = time.monotonic() + 5.0
            while not d.done and time.monotonic() < stop_by:
                d.cycle()
        finally:
            d.shutdown()
            unfreeze_gc()
        result["exit_code"] = d.exit_code
        return result
    finally:
        drives.close()


def _worker_main(spec_path: str) -> int:
    spec = json.loads(Path(spec_path).read_text())
    fn = _send_periodic_worker if spec["kind"] == "send_periodic" else _daemon_worker
    result = fn(spec)
    Path(spec["result"]).write_text(json.dumps(jsonable(result), allow_nan=False))
    return 0


def _run_worker(spec: dict[str, Any], folder: Path, tag: str,
                timeout_s: float) -> dict[str, Any]:
    """One ``--worker`` child (reaped whatever happens); its result, or why there is none."""
    from firmware_py.sil.harness import child_process, log_tail

    spec = {**spec, "result": str(folder / f"{tag}.result.json")}
    spec_path = folder / f"{tag}.spec.json"
    spec_path.write_text(json.dumps(spec))
    log_path = folder / f"{tag}.log"
    cmd = [sys.executable, "-m", "tools.bench.bench_loop", "--worker",
           str(spec_path)]
    with child_process(cmd, log_path) as proc:
        try:
            rc = proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return {"ok": False, "error": f"no result within {timeout_s:.0f} s: "
                                          f"{log_tail(log_path, 5)}"}
    result = Path(spec["result"])
    if rc != 0 or not result.exists():
        return {"ok": False, "error": f"worker exited {rc}: {log_tail(log_path, 8)}"}
    return {"ok": True, **json.loads(result.read_text())}


def _fifo_state(fifo: int, realtime: dict[str, list[str]] | None) -> bool:
    applied = (realtime or {}).get("applied", [])
    return bool(fifo) and any("SCHED_FIFO" in a for a in applied)


def send_periodic_row(rate_hz: float, fifo: int, seconds: float,
                      folder: Path) -> dict[str, Any]:
    """python-can's ``send_periodic`` at ``rate_hz`` (see the module doc)."""
    r = _run_worker({"kind": "send_periodic", "rate_hz": rate_hz, "fifo": fifo,
                     "seconds": seconds}, folder, f"sp-{int(rate_hz)}-{fifo}", seconds + 60.0)
    row = {"kind": "send_periodic", "backend": "virtual", "rate_hz": rate_hz,
           "sched": "fifo" if fifo else "normal", "fifo_priority": fifo, **r}
    if r["ok"]:
        row["fifo_granted"] = _fifo_state(fifo, r.get("realtime"))
        row["overrun_pct"] = 100.0 * r["late_by_a_period"] / max(1, r["samples"])
        row.update(state="-", why="no daemon (python-can's cyclic sender)")
    return row


# --------------------------------------------------------------------------- daemon rows


def _write_bus(path: Path, bus_path: str, section: str, **keys: Any) -> Path:
    """A copy of the bus file ``bus_path`` with ``section.key`` values replaced."""
    doc = yaml.safe_load(Path(bus_path).read_text())
    doc.setdefault(section, {}).update(keys)
    path.write_text(yaml.safe_dump(doc))
    return path


@contextlib.contextmanager
def _backend(backend: str, rate_hz: float, folder: Path,
             scenario: str) -> Iterator[tuple[str, str]]:
    """What the daemon needs for ``backend``, started (and stopped, reaped) here; yields the
    bus file for the daemon ("" in-process) and the link (bus server URL, pty)."""
    if backend == "inprocess":
        yield "", "in-process"
        return
    from firmware_py.core.config import resolve
    from firmware_py.sil.harness import sil_target
    from hal.bus_config import load_bus

    bus_path = str(resolve("can_remote" if backend == "can" else "serial_pty", "bus"))
    work = folder / f"target-{backend}-{int(rate_hz)}"
    work.mkdir(exist_ok=True)
    with sil_target(load_bus(bus_path), bus_path, scenario, work, realtime=True,
                    rate_hz=rate_hz) as tgt:
        if backend == "can":
            yield (str(_write_bus(work / "bus.yaml", bus_path, "can", channel=tgt.channel)),
                   str(tgt.channel))
        else:
            # (the serial target exits by itself when the daemon closes the pty)
            yield (str(_write_bus(work / "bus.yaml", bus_path, "serial",
                                  port=tgt.serial_port)), str(tgt.serial_port))


def daemon_row(backend: str, rate_hz: float, fifo: int, seconds: float, folder: Path, *,
               spin_us: float = 0.0, wide_limits: bool = True,
               scenario: str = "lemniscate") -> dict[str, Any]:
    """The daemon's loop over ``backend`` at ``rate_hz`` for ``seconds`` of RUNNING."""
    tag = f"d-{backend}-{int(rate_hz)}-{fifo}-{'w' if wide_limits else 'n'}"
    run = folder / tag
    run.mkdir(exist_ok=True)
    row: dict[str, Any] = {"kind": "daemon", "backend": backend, "rate_hz": rate_hz,
                           "sched": "fifo" if fifo else "normal", "fifo_priority": fifo,
                           "spin_us": spin_us, "wide_limits": wide_limits}
    try:
        with _backend(backend, rate_hz, run, scenario) as (bus_file, link):
            row["link"] = link
            cfg: dict[str, Any] = {
                "scenario": scenario, "rate_hz": rate_hz, "timing": "realtime",
                "lockstep_clock": "wall", "weights_dir": str(run / "w"),
                "command_socket": str(run / "c.sock"), "telemetry_socket": str(run / "t.sock"),
                "checkpoint_interval_s": 0, "warm_start": False, "connect_wait_s": 10.0,
                "stats_window": max(16, round(rate_hz * (seconds + 5.0))),
                "realtime": {"sched_fifo_priority": fifo, "spin_us": spin_us,
                             "gc_freeze": True}}
            if backend == "inprocess":  # lockstep with its own plant, on the wall clock
                cfg.update(transport="inprocess", timing="lockstep")
            else:
                cfg["bus"] = bus_file
            if wide_limits:
                limit = max(1, round(WIDE_LIMIT_S * rate_hz))
                cfg["safety"] = {"feedback_stale_periods": limit,
                                 "max_consecutive_overruns": limit,
                                 "max_missed_deadlines": limit, "max_period_s": WIDE_LIMIT_S}
            (run / "daemon.yaml").write_text(yaml.safe_dump(cfg))
            r = _run_worker({"kind": "daemon", "backend": backend, "seconds": seconds,
                             "config": str(run / "daemon.yaml")}, run, "worker",
                            seconds + START_TIMEOUT_S + 60.0)
    except Exception as exc:  # a target or bus server that did not start: a row that says so
        r = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    row.update(r)
    if r["ok"]:
        row["fifo_granted"] = _fifo_state(fifo, r.get("realtime"))
        row["why"] = _why(r)
    else:
        row.update(state="no result", why=r["error"])
    return row


def _why(r: dict[str, Any]) -> str:
    """Why the daemon is in the state it ended in, in one line."""
    if not r.get("came_up"):
        return f"never RUNNING: {r.get('connect_error') or r.get('state_reason') or '?'}"
    f = r.get("fault")
    if r["state"] == "RUNNING":
        return ("ran the whole window" if not r["faults_in_window"]
                else f"re-armed after {r['faults_in_window']} fault(s), last: {f['message']}")
    reason = r.get("state_reason") or ""
    return f"{reason}" + (f"; fault {f['kind']}: {f['message']}" if f else "")


# --------------------------------------------------------------------------- tables


def _fmt(v: Any, spec: str = ".0f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(
        v, spec)


def _ratio(a: Any, b: Any) -> str:
    if not a or not b or not all(isinstance(x, int | float) and math.isfinite(x) and x > 0
                                 for x in (a, b)):
        return "-"
    return f"{a / b:.1f}"


def print_loop_table(rows: list[dict[str, Any]], title: str) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    t = Table(title=title, box=box.SIMPLE_HEAVY)
    for col in ("rate", "sched", "what", "median us", "p99 us", "p99.9 us", "max us",
                "overruns", "x ct med", "x ct p99", "x ct p99.9", "state: why"):
        t.add_column(col, justify="left" if col in ("what", "state: why", "sched") else "right",
                     overflow="fold")
    ct = {(r["rate_hz"], r["sched"]): r for r in rows if r["kind"] == "cyclictest" and r["ok"]}
    for r in rows:
        what = {"cyclictest": "cyclictest", "send_periodic": "python-can send_periodic"}.get(
            r["kind"], f"daemon, {r['backend']}")
        sched = r["sched"]
        if r["sched"] == "fifo":
            sched = f"FIFO {r['fifo_priority']}" if r.get("fifo_granted") else "FIFO refused"
        if not r.get("ok"):
            t.add_row(f"{r['rate_hz']:.0f}", sched, what, *["-"] * 8, r.get("error", "?"))
            continue
        base = ct.get((r["rate_hz"], r["sched"]), {})
        state = r.get("state", "-")
        t.add_row(f"{r['rate_hz']:.0f}", sched, what, _fmt(r["median_us"]), _fmt(r["p99_us"]),
                  _fmt(r["p999_us"]), _fmt(r["max_us"]), f"{r['overrun_pct']:.2f} %",
                  _ratio(r["median_us"], base.get("median_us")),
                  _ratio(r["p99_us"], base.get("p99_us")),
                  _ratio(r["p999_us"], base.get("p999_us")),
                  f"{state}: {r.get('why', '')}" if state != "-" else r.get("why", ""))
    Console(width=200).print(t)


# --------------------------------------------------------------------------- main


def run_loop_bench(rates: tuple[float, ...], seconds: float, folder: Path, *,
                   fifo_priority: int = FIFO_PRIORITY, spin_us: float = 0.0,
                   backends: tuple[str, ...] = BACKENDS,
                   on_row: Callable[[dict[str, Any]], None] | None = None
                   ) -> list[dict[str, Any]]:
    """Every row of the loop-timing table; see the module doc."""
    rows: list[dict[str, Any]] = []

    def add(row: dict[str, Any]) -> None:
        rows.append(row)
        if on_row is not None:
            on_row(row)

    for rate in rates:
        for fifo in (0, fifo_priority):
            add(cyclictest_row(rate, fifo, seconds, folder))
            add(send_periodic_row(rate, fifo, seconds, folder))
            for backend in backends:
                add(daemon_row(backend, rate, fifo, seconds, folder, spin_us=spin_us))
    ct = {(r["rate_hz"], r["sched"]): r for r in rows if r["kind"] == "cyclictest" and r["ok"]}
    for r in rows:  # the ratios to cyclictest at the same rate and policy, same run
        base = ct.get((r["rate_hz"], r["sched"]))
        if r.get("ok") and base is not None:
            r["x_cyclictest"] = {k: (r[k] / base[k] if base[k] and r[k] is not None else None)
                                 for k in ("median_us", "p99_us", "p999_us", "max_us")}
    return rows


def stop_on_sigterm() -> None:
    """SIGTERM ends the bench like Ctrl-C, through every ``finally``: the children it started
    (workers, SIL targets, bus servers) are terminated and reaped on the way out."""

    def handler(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, handler)


def _progress(row: dict[str, Any]) -> None:
    what = row["kind"] + ("" if row["kind"] != "daemon" else f" {row['backend']}")
    fig = (f"p99 {_fmt(row.get('p99_us'))} us, {row.get('state', '-')}" if row.get("ok")
           else row.get("error", "?"))
    print(f"  {row['rate_hz']:.0f} Hz {row['sched']:6s} {what:18s} {fig}", flush=True)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench_loop")
    p.add_argument("--seconds", type=float, default=4.0, help="measured time per row, s")
    p.add_argument("--quick", action="store_true",
                   help="0.5 s per row at 500 Hz only: proves the bench runs, measures nothing")
    p.add_argument("--out", type=Path, default=Path("out/bench"),
                   help="folder for loop.json (default out/bench)")
    p.add_argument("--rates", default="500,1000", help="loop rates, Hz, comma-separated")
    p.add_argument("--fifo-priority", type=int, default=FIFO_PRIORITY,
                   help="SCHED_FIFO priority of the FIFO rows (default 80)")
    p.add_argument("--spin-us", type=float, default=0.0,
                   help="the daemon clock's busy-wait before each deadline, us (default 0)")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        return _worker_main(args.worker)
    stop_on_sigterm()
    rates = tuple(float(x) for x in args.rates.split(","))
    seconds = args.seconds
    if args.quick:
        rates, seconds = rates[:1], 0.5
    machine = machine_info()
    print(f"machine: {machine['cores']} cores, {machine['cpu']}, Linux {machine['kernel']}, "
          f"SCHED_FIFO {'granted' if machine['sched_fifo_granted'] else 'refused: '}"
          f"{'' if machine['sched_fifo_granted'] else machine['sched_fifo_detail']}, "
          f"cyclictest {'at ' + machine['cyclictest'] if machine['cyclictest'] else 'missing'}",
          flush=True)
    t0 = time.monotonic()
    folder = Path(tempfile.mkdtemp(prefix="rbfb-loop-"))  # $TMPDIR, else /tmp
    try:
        rows = run_loop_bench(rates, seconds, folder, fifo_priority=args.fifo_priority,
                              spin_us=args.spin_us, on_row=_progress)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    print_loop_table(rows, f"loop timing: wake-up latency, {seconds:g} s per row "
                           "(x ct: ratio to cyclictest at the same rate and policy)")
    doc = {"bench": "loop", "seconds_per_row": seconds, "rates_hz": list(rates),
           "machine": machine, "loadavg_at_end": list(os.getloadavg()),
           "wall_s": time.monotonic() - t0, "rows": rows}
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "loop.json"
    path.write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
