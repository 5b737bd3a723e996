"""`rbfbot sil`: a scenario over a real bus to a separate SIL target process.

It starts what the run needs: for CAN a python-can-remote server on 127.0.0.1 hosting a
python-can ``virtual`` bus, then the SIL target (`python -m sim_target.main`) as a child
process, then connects the controller through the HAL, runs the scenario and prints the
same summary as the in-process runner. Everything it started is stopped on success, on
error and on Ctrl-C: children are terminated and reaped.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from firmware_py.config import resolve
from firmware_py.runner import RunResult, run_scenario
from firmware_py.scenario import Resolved, load_scenario
from hal.bus_config import BusConfig, load_bus
from hal.factory import open_drives


@contextlib.contextmanager
def child_process(cmd: list[str], stop_timeout_s: float = 5.0) -> Iterator[subprocess.Popen]:
    """A real child process that is terminated (then killed) and reaped on exit."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, text=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(stop_timeout_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for f in (proc.stdout, proc.stderr):
            if f is not None:
                f.close()


def _wait_file(path: Path, proc: subprocess.Popen, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > 0:
            return path.read_text().strip()
        if proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr else ""
            raise RuntimeError(f"SIL target exited with {proc.returncode}: {err.strip()}")
        time.sleep(0.02)
    raise TimeoutError(f"SIL target did not publish its pty in {timeout_s} s")


def target_command(transport: str, scenario: str, bus_config: str, *, realtime: bool,
                   channel: str | None = None, pty_file: Path | None = None,
                   faults: tuple[str, ...] = ()) -> list[str]:
    cmd = [sys.executable, "-m", "sim_target.main", "--bus", transport, "--bus-config",
           bus_config, "--scenario", scenario]
    if realtime:
        cmd.append("--realtime")
    if channel:
        cmd += ["--channel", channel]
    if pty_file is not None:
        cmd += ["--pty-file", str(pty_file)]
    for f in faults:
        cmd += ["--fault", f]
    return cmd


def run_sil(res: Resolved, scenario_arg: str, bus: BusConfig, bus_path: str, *,
            realtime: bool = False, torque: str | None = None, can_log: Path | None = None,
            faults: tuple[str, ...] = ()) -> RunResult:
    """Run ``res`` over ``bus`` against a SIL target child process."""
    bus = dataclasses.replace(bus, lockstep=not realtime)
    with contextlib.ExitStack() as stack, tempfile.TemporaryDirectory() as tmp:
        channel = serial_port = None
        if bus.transport == "can":
            from hal.can_remote_server import RemoteBusServer

            if bus.can.interface == "remote":
                server = stack.enter_context(RemoteBusServer("rbfbot_sil",
                                                             bus.can.remote_server_port))
                channel = server.url
            cmd = target_command("can", scenario_arg, bus_path, realtime=realtime,
                                 channel=channel, faults=faults)
            proc = stack.enter_context(child_process(cmd))
        elif bus.transport == "serial":
            pty_file = Path(tmp) / "pty"
            cmd = target_command("serial", scenario_arg, bus_path, realtime=realtime,
                                 pty_file=pty_file, faults=faults)
            proc = stack.enter_context(child_process(cmd))
            serial_port = _wait_file(pty_file, proc, 10.0)
        else:
            raise ValueError(f"rbfbot sil needs a can or serial bus, not {bus.transport!r}")
        drives = open_drives(bus, res.period_s, serial_port=serial_port, can_channel=channel,
                             log_path=can_log)
        stack.callback(drives.close)
        try:
            drives.connect(bus.connect_timeout_s)
            drives.arm(bus.arm_timeout_s)
            result = run_scenario(res, torque=torque, drives=drives, realtime=realtime)
        finally:
            with contextlib.suppress(Exception):
                drives.disarm()
        result.summary["transport"] = bus.transport
        result.summary["target_pid"] = proc.pid
        return result


def add_sil_subparser(sub: Any) -> None:
    p = sub.add_parser("sil", help="run a scenario over CAN or serial against a SIL target")
    p.add_argument("--bus", choices=("can", "serial"), required=True)
    p.add_argument("--bus-config", default=None,
                   help="bus YAML (default config/bus/can_remote.yaml or serial_pty.yaml)")
    p.add_argument("--scenario", default="lemniscate_short")
    p.add_argument("--controller", choices=("rbf", "pd", "ct"), default=None)
    p.add_argument("--realtime", action="store_true", help="wall-clock time instead of lockstep")
    p.add_argument("--out", default=None)
    p.add_argument("--can-log", default=None, help="record CAN traffic (.asc or .log)")
    p.add_argument("--fault", action="append", default=[], help="passed to the SIL target")
    p.set_defaults(func=cmd_sil)


def cmd_sil(args: argparse.Namespace) -> int:
    from rich.console import Console

    from firmware_py.cli import _scenario_table

    bus_path = str(resolve(args.bus_config or ("can_remote" if args.bus == "can"
                                               else "serial_pty"), "bus"))
    bus = load_bus(bus_path)
    if bus.transport != args.bus:
        bus = dataclasses.replace(bus, transport=args.bus)
    res = load_scenario(args.scenario)
    r = run_sil(res, args.scenario, bus, bus_path, realtime=args.realtime, torque=args.controller,
                can_log=Path(args.can_log) if args.can_log else None, faults=tuple(args.fault))
    out = Path(args.out) if args.out else Path("out") / "sil" / f"{res.scenario.name}_{args.bus}"
    r.write(out)
    Console().print(_scenario_table(r.summary))
    print(json.dumps({"transport": args.bus, "realtime": args.realtime,
                      "overruns": r.summary["overruns"], "drive_stats": r.summary["drive_stats"]}))
    print(f"summary: {out / 'summary.json'}")
    return 0
