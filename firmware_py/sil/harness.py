"""`rbfbot sil`: a scenario over a real bus to a separate SIL target process.

It starts what the run needs: for CAN a python-can-remote server on 127.0.0.1 hosting a
python-can ``virtual`` bus, then the SIL target (`python -m sim_target.main`) as a child
process, then connects the controller through the HAL, runs the scenario and prints the
same summary as the in-process runner. Everything it started is stopped on success, on
error and on Ctrl-C: children are terminated and reaped.
"""

from __future__ import annotations

import contextlib
import dataclasses
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml

from firmware_py.core.config import resolve
from firmware_py.core.processes import die_with_parent
from firmware_py.sil.fault_link import (
    CanFaultRelay,
    LinkFaults,
    LinkFaultsConfig,
    SerialFaultRelay,
)
from firmware_py.sim.runner import RunResult, run_scenario
from firmware_py.sim.scenario import SimScenario
from hal.bus_config import BusConfig, load_bus
from hal.errors import HalError
from hal.factory import open_drives


@contextlib.contextmanager
def child_process(cmd: list[str], log_path: Path,
                  stop_timeout_s: float = 5.0) -> Iterator[subprocess.Popen]:
    """A real child process, its stdout and stderr going to ``log_path`` (a file, never a
    pipe nobody reads: a chatty child would block on a full pipe), terminated (then killed)
    and reaped on exit, and dying with this process even when it is SIGKILLed."""
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, preexec_fn=die_with_parent())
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


def log_tail(path: Path, lines: int = 15) -> str:
    """The last ``lines`` lines of a child's log (empty if there is none)."""
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return ""
    return "\n".join(text.strip().splitlines()[-lines:])


def _wait_file(path: Path, proc: subprocess.Popen, log_path: Path, timeout_s: float) -> str:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if path.exists() and path.stat().st_size > 0:
            return path.read_text().strip()
        if proc.poll() is not None:
            raise RuntimeError(f"SIL target exited with {proc.returncode}: "
                               f"{log_tail(log_path)}")
        time.sleep(0.02)
    raise TimeoutError(f"SIL target did not publish its pty in {timeout_s} s")


def target_command(transport: str, scenario: str, bus_config: str, *, realtime: bool,
                   channel: str | None = None, pty_file: Path | None = None,
                   faults: tuple[str, ...] = (), rate_hz: float | None = None) -> list[str]:
    """The SIL target's command line (``python -m sim_target.main ...``)."""
    cmd = [sys.executable, "-m", "sim_target.main", "--bus", transport, "--bus-config",
           bus_config, "--scenario", scenario]
    if realtime:
        cmd.append("--realtime")
    if rate_hz is not None:
        cmd += ["--rate-hz", repr(float(rate_hz))]
    if channel:
        cmd += ["--channel", channel]
    if pty_file is not None:
        cmd += ["--pty-file", str(pty_file)]
    for f in faults:
        cmd += ["--fault", f]
    return cmd


@dataclasses.dataclass(frozen=True, slots=True)
class SilTarget:
    """A running SIL target child and where to reach it.

    Attributes:
        proc: the target process.
        bus: the bus configuration to connect with (channel / port filled in).
        log_path: the target's stdout and stderr.
        channel: CAN: the python-can channel (python-can-remote URL when it hosts one).
        serial_port: serial: the pty device the target opened.
    """

    proc: subprocess.Popen
    bus: BusConfig
    log_path: Path
    channel: str | None = None
    serial_port: str | None = None
    #: The fault-injecting link between the host and the target, when there is one.
    link: LinkFaults | None = None

    def log_tail(self, lines: int = 15) -> str:
        return log_tail(self.log_path, lines)


@contextlib.contextmanager
def sil_target(bus: BusConfig, bus_path: str, scenario_arg: str, workdir: Path, *,
               realtime: bool = False, faults: tuple[str, ...] = (),
               rate_hz: float | None = None,
               link_faults: LinkFaultsConfig | None = None) -> Iterator[SilTarget]:
    """Start what a SIL run over ``bus`` needs, the target last; stop and reap it all.

    CAN with ``interface: remote``: a python-can-remote server on a free 127.0.0.1 port
    first. Serial: waits for the target to publish its pty. ``workdir`` holds the target's
    log (and the pty file). ``rate_hz`` overrides the scenario's control rate.
    ``link_faults``: a fault-injecting link (:mod:`firmware_py.sil.fault_link`)
    between the host and the target: on CAN a second bus server for the host, bridged to
    the target's; on serial a pty of its own in front of the target's.
    """
    bus = dataclasses.replace(bus, lockstep=not realtime)
    log_path = workdir / "target.log"
    with contextlib.ExitStack() as stack:
        if bus.transport == "can":
            from hal.can_remote_server import RemoteBusServer

            channel = bus.can.channel
            if bus.can.interface == "remote":
                server = stack.enter_context(RemoteBusServer("rbfbot_sil",
                                                             bus.can.remote_server_port))
                channel = server.url
            elif link_faults is not None:
                raise ValueError("a fault-injecting link needs interface: remote")
            cmd = target_command("can", scenario_arg, bus_path, realtime=realtime,
                                 channel=channel, faults=faults, rate_hz=rate_hz)
            proc = stack.enter_context(child_process(cmd, log_path))
            link = None
            if link_faults is not None:
                host = stack.enter_context(RemoteBusServer("rbfbot_host", 0))
                link = LinkFaults(link_faults)
                stack.enter_context(CanFaultRelay(host.url, channel, link))
                channel = host.url
            if bus.can.interface == "remote":
                bus = dataclasses.replace(bus, can=dataclasses.replace(bus.can,
                                                                        channel=channel))
            yield SilTarget(proc, bus, log_path, channel=channel, link=link)
        elif bus.transport == "serial":
            pty_file = workdir / "pty"
            cmd = target_command("serial", scenario_arg, bus_path, realtime=realtime,
                                 pty_file=pty_file, faults=faults, rate_hz=rate_hz)
            proc = stack.enter_context(child_process(cmd, log_path))
            port = _wait_file(pty_file, proc, log_path, 10.0)
            link = None
            if link_faults is not None:
                link = LinkFaults(link_faults)
                port = stack.enter_context(SerialFaultRelay(port, link)).host_port
            bus = dataclasses.replace(bus, serial=dataclasses.replace(bus.serial, port=port))
            yield SilTarget(proc, bus, log_path, serial_port=port, link=link)
        else:
            raise ValueError(f"a SIL target needs a can or serial bus, not {bus.transport!r}")


def write_bus_file(path: Path, bus_path: str, channel: str) -> Path:
    """A copy of the bus file ``bus_path`` at ``path`` with ``can.channel`` set (the URL of
    this run's bus server); returns ``path``."""
    doc = yaml.safe_load(Path(bus_path).read_text())
    doc.setdefault("can", {})["channel"] = channel
    path.write_text(yaml.safe_dump(doc))
    return path


@dataclasses.dataclass(frozen=True, slots=True)
class SilDaemon:
    """A control daemon process (`rbfbot run`) against a :class:`SilTarget`.

    Attributes:
        proc: the daemon process; output in ``log_path``.
        target: the SIL target it drives.
        cfg: the daemon configuration written to ``cfg_path`` (plain YAML data).
    """

    proc: subprocess.Popen
    target: SilTarget
    cfg: dict[str, Any]
    cfg_path: Path
    log_path: Path


@contextlib.contextmanager
def sil_daemon(folder: Path, *, tag: str = "a", scenario: str = "lemniscate_short",
               rate_hz: float = 500.0, timing: str = "lockstep", clock: str = "simulated",
               faults: tuple[str, ...] = (), bus_name: str = "can_remote",
               link_faults: LinkFaultsConfig | None = None,
               **overrides: Any) -> Iterator[SilDaemon]:
    """Bus server, SIL target at ``rate_hz`` and a daemon process over the CAN bus
    ``bus_name``, started in that order and stopped (and reaped) in the reverse order.

    Every file (configs, logs, sockets, weights, run and CAN logs) goes into ``folder``,
    which should have a short path (Unix sockets). ``timing`` is the daemon's (``lockstep``
    or ``realtime``, the target follows), ``clock`` its ``lockstep_clock``; ``overrides``
    replace keys of the daemon file (nested dicts are merged).
    """
    bus_path = str(resolve(bus_name, "bus"))
    work = folder / f"target-{tag}"
    work.mkdir(exist_ok=True)
    with sil_target(load_bus(bus_path), bus_path, scenario, work,
                    realtime=timing == "realtime", faults=faults, rate_hz=rate_hz,
                    link_faults=link_faults) as tgt:
        bus_file = (write_bus_file(folder / f"bus-{tag}.yaml", bus_path, tgt.channel)
                    if tgt.channel else Path(bus_path))
        cfg: dict[str, Any] = {
            "scenario": scenario, "rate_hz": rate_hz, "bus": str(bus_file),
            "timing": timing, "lockstep_clock": clock,
            "weights_dir": str(folder / "weights"),
            "command_socket": str(folder / f"c{tag}.sock"),
            "telemetry_socket": str(folder / f"t{tag}.sock"),
            "run_log": str(folder / f"run-{tag}.f64"),
            "can_log": str(folder / f"can-{tag}.log"),
            "checkpoint_interval_s": 0, "lockstep_timeout_s": 0.2,
            "run_for_s": 600,  # bounded even if the caller breaks
            "realtime": {"spin_us": 0, "gc_freeze": True},
        }
        for key, value in overrides.items():
            if isinstance(value, dict) and isinstance(cfg.get(key), dict):
                cfg[key] = {**cfg[key], **value}
            else:
                cfg[key] = value
        cfg_path = folder / f"daemon-{tag}.yaml"
        cfg_path.write_text(yaml.safe_dump(cfg))
        log_path = folder / f"daemon-{tag}.log"
        cmd = [sys.executable, "-m", "firmware_py.cli.daemon", "run", "--config", str(cfg_path)]
        with child_process(cmd, log_path) as proc:
            yield SilDaemon(proc, tgt, cfg, cfg_path, log_path)


def run_sil(res: SimScenario, scenario_arg: str, bus: BusConfig, bus_path: str, *,
            realtime: bool = False, torque: str | None = None, can_log: Path | None = None,
            faults: tuple[str, ...] = (),
            link_faults: LinkFaultsConfig | None = None) -> RunResult:
    """Run ``res`` over ``bus`` against a SIL target child process (through a
    fault-injecting link when ``link_faults`` is given)."""
    with tempfile.TemporaryDirectory() as tmp, sil_target(
            bus, bus_path, scenario_arg, Path(tmp), realtime=realtime, faults=faults,
            link_faults=link_faults) as tgt:
        drives = open_drives(tgt.bus, res.period_s, serial_port=tgt.serial_port,
                             can_channel=tgt.channel, log_path=can_log)
        try:
            drives.connect(bus.connect_timeout_s)
            drives.arm(bus.arm_timeout_s)
            result = run_scenario(res, torque=torque, drives=drives, realtime=realtime)
        except HalError as exc:
            if tgt.proc.poll() is None:
                raise
            raise HalError(f"{exc} (the SIL target exited with {tgt.proc.returncode}: "
                           f"{tgt.log_tail()})") from exc
        finally:
            with contextlib.suppress(Exception):
                drives.disarm()
            drives.close()
        result.summary["transport"] = bus.transport
        result.summary["target_pid"] = tgt.proc.pid
        if tgt.link is not None:
            result.summary["link_faults"] = tgt.link.stats.as_dict()
        return result
