"""``rbfbot sim``: run the SIL target (two emulated ODrives on the simulated plant).

``rbfbot sim`` and ``python -m sim_target.main`` (for scripts and tests that need a real
child process) take the same options.

A bare ``rbfbot sim`` (no ``--bus-config``) behaves like factory-fresh ODrives on the
current firmware line (0.6; ``--odrive-fw 0.5`` for the 0.5 line): watchdog off, heartbeat
every 100 ms, encoder estimates every 10 ms, position control, ASCII checksums optional,
and real time until the first lockstep SYNC (CAN) or ``y`` line (serial) arrives, after
which it stays in lockstep. A bus file given with ``--bus-config`` configures the drives
(its ``target`` section, its ``odrive_fw`` and its ``lockstep``), as a user configures a
board; ``--lockstep`` / ``--realtime`` override the time mode either way.

Examples::

    rbfbot sim --bus can --realtime --start-bus-server
    rbfbot sim --bus can --scenario lemniscate --rate-hz 500 --start-bus-server
    python -m sim_target.main --bus can --channel ws://127.0.0.1:PORT/
    python -m sim_target.main --bus serial --pty-file /tmp/rbfbot.pty
    python -m sim_target.main --bus can --realtime --fault drive_error:right@5.0 \\
        --fault heartbeat_stop:left@3.0 --max-seconds 10

Exit status: 0 after SIGTERM/SIGINT, ``--max-seconds`` or (serial) the host closing the
port; 1 if the transport cannot be opened or fails; 2 for a configuration error.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import signal
import sys
import time
import urllib.parse
from types import FrameType
from typing import Any

import can

from firmware_py.core.config import ConfigError
from firmware_py.core.logs import setup_logging
from firmware_py.core.runtime import (
    AUTO,
    announce_channel,
    announced_channel,
    channel_file,
    withdraw_channel,
)
from hal.bus_config import BusConfig, load_bus
from hal.can_remote_server import RemoteBusServer, RemoteServerError
from hal.odrive.firmware import DEFAULT_FW
from sim_target.frontends.can_target import BusLostError, CanTarget
from sim_target.frontends.faults import FaultSpec, parse_fault
from sim_target.frontends.frontend_base import TargetFrontEnd
from sim_target.frontends.serial_target import SerialTarget
from sim_target.odrive.target_spec import TargetSpec, load_target_spec
from sim_target.options import DEFAULT_BUS_CONFIGS, add_sim_arguments, add_sim_subparser
from sim_target.physics.spec import PlantScenario, load_plant_scenario
from sim_target.target_core import TargetCore

__all__ = ["DEFAULT_BUS_CONFIGS", "add_sim_arguments", "add_sim_subparser", "main", "run_sim"]

log = logging.getLogger("sim_target.main")

def _bus_config(args: argparse.Namespace) -> tuple[BusConfig, TargetSpec]:
    """The bus file chosen by ``--bus`` / ``--bus-config`` and its ``target`` section
    (raises ConfigError). Without ``--bus-config`` only the transport settings of the
    default file are used: the drives get factory settings (:class:`TargetSpec`'s
    defaults)."""
    name = args.bus_config or DEFAULT_BUS_CONFIGS[args.bus or "can"]
    cfg = load_bus(name)
    if args.odrive_fw is not None:
        cfg = dataclasses.replace(cfg, odrive_fw=args.odrive_fw)
    if args.bus_config and args.bus is not None and args.bus != cfg.transport:
        raise ConfigError(args.bus_config, "transport",
                          f"is {cfg.transport!r} but --bus {args.bus} was given")
    if cfg.transport not in DEFAULT_BUS_CONFIGS:
        raise ConfigError(args.bus_config or "", "transport",
                          f"{cfg.transport!r} cannot be served by the SIL target; use can or "
                          "serial")
    if not args.bus_config:
        return dataclasses.replace(cfg, odrive_fw=args.odrive_fw or DEFAULT_FW), TargetSpec()
    return cfg, load_target_spec(name)


def _faults(args: argparse.Namespace, transport: str) -> list[FaultSpec]:
    faults = [parse_fault(text) for text in args.fault]
    for f in faults:
        if f.kind == "heartbeat_stop" and transport != "can":
            raise ValueError(f"{f}: the ASCII protocol has no heartbeats")
    return faults


def _open_can(cfg: BusConfig, channel: str, stop: list[bool]) -> can.BusABC:
    """Open the python-can bus, retrying refused connections for ``connect_timeout_s``."""
    deadline = time.monotonic() + cfg.connect_timeout_s
    while True:
        try:
            return can.Bus(interface=cfg.can.interface, channel=channel,
                           bitrate=cfg.can.bitrate, **cfg.can.options)
        except OSError as exc:  # e.g. the python-can-remote server is not up yet
            if stop[0] or time.monotonic() >= deadline:
                raise
            log.debug("CAN bus not reachable yet (%s); retrying", exc)
            time.sleep(0.1)


def run_sim(args: argparse.Namespace) -> int:
    """Run the SIL target as ``args`` (from :func:`add_sim_arguments`) say; exit status."""
    setup_logging(args.log_level, "info", ("sim_target",))
    try:
        cfg, spec = _bus_config(args)
        res = load_plant_scenario(args.scenario)
        if args.rate_hz is not None:
            if not (math.isfinite(args.rate_hz) and 1.0 <= args.rate_hz <= 20_000.0):
                raise ValueError(f"--rate-hz must be in [1, 20000] Hz, got {args.rate_hz!r}")
            res = res.with_rate(args.rate_hz)
        faults = _faults(args, cfg.transport)
        if args.max_seconds is not None and not (
                math.isfinite(args.max_seconds) and args.max_seconds > 0.0):
            raise ValueError(f"--max-seconds must be a finite number > 0, "
                             f"got {args.max_seconds!r}")
    except ConfigError as exc:
        print(f"rbfbot sim: configuration error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"rbfbot sim: {exc}", file=sys.stderr)
        return 2

    stop = [False]
    holder: list[TargetFrontEnd] = []

    def on_signal(signum: int, _frame: FrameType | None) -> None:
        stop[0] = True
        for t in holder:
            t.request_stop()

    previous: dict[int, Any] = {}
    for sig in (signal.SIGTERM, signal.SIGINT):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread: the caller handles signals
            pass
    try:
        with contextlib.ExitStack() as stack:
            if args.start_bus_server:
                try:
                    args.channel = _start_bus_server(stack, cfg, args.channel)
                except (ValueError, RemoteServerError) as exc:
                    print(f"rbfbot sim: --start-bus-server: {exc}", file=sys.stderr)
                    return 2 if isinstance(exc, ValueError) else 1
            return _serve(args, cfg, spec, res, faults, stop, holder)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _start_bus_server(stack: contextlib.ExitStack, cfg: BusConfig, channel: str | None) -> str:
    """Host the python-can-remote bus of ``cfg`` (or ``channel``); returns its URL."""
    if cfg.transport != "can" or cfg.can.interface != "remote":
        raise ValueError("needs a CAN bus file with interface: remote")
    url = channel or cfg.can.channel
    if url == AUTO:  # a free port, announced in the runtime folder for the daemon
        port = 0
    else:
        try:
            port = urllib.parse.urlsplit(url).port
        except ValueError as exc:
            raise ValueError(f"bad channel {url!r}: {exc}") from exc
        if not port:
            raise ValueError(f"channel {url!r} names no port (ws://127.0.0.1:PORT/)")
    server = stack.enter_context(RemoteBusServer("rbfbot", port))
    if url == AUTO:
        where = announce_channel(server.url)
        stack.callback(withdraw_channel, server.url)
        log.info("rbfbot sim: hosting the CAN bus at %s (announced in %s)", server.url, where)
    else:
        log.info("rbfbot sim: hosting the CAN bus at %s", server.url)
    return server.url


def _serve(args: argparse.Namespace, cfg: BusConfig, spec: TargetSpec, res: PlantScenario,
           faults: list[FaultSpec], stop: list[bool], holder: list[TargetFrontEnd]) -> int:
    if args.lockstep or args.realtime:
        lockstep, auto = bool(args.lockstep), False
    elif args.bus_config:
        lockstep, auto = cfg.lockstep, False
    else:
        lockstep, auto = False, True
    mode = "lockstep" if lockstep else "realtime until SYNC" if auto else "realtime"
    core = TargetCore(res, spec, cfg.node_ids, cfg.directions, cfg.odrive_fw)
    target: CanTarget | SerialTarget
    if cfg.transport == "can":
        channel = args.channel or cfg.can.channel
        if channel == AUTO:  # someone else hosts the bus and announced it
            found = announced_channel()
            if found is None:
                print(f"rbfbot sim: channel: auto, but no bus is announced in "
                      f"{channel_file()}: add --start-bus-server, or give --channel URL",
                      file=sys.stderr)
                return 2
            channel = found
        try:
            bus = _open_can(cfg, channel, stop)
        except Exception as exc:  # any failure to reach the bus is fatal here
            print(f"rbfbot sim: cannot open CAN bus {cfg.can.interface}:{channel}: {exc}",
                  file=sys.stderr)
            return 1
        target = CanTarget(core, bus, res.period_s, lockstep, auto_lockstep=auto)
        where = f"interface={cfg.can.interface} channel={channel}"
    else:
        if args.channel:
            log.warning("--channel is ignored for the serial transport")
        try:
            target = SerialTarget(core, None, res.period_s, lockstep, spec.require_checksums,
                                  auto_lockstep=auto)
        except OSError as exc:
            print(f"rbfbot sim: cannot open a pty: {exc}", file=sys.stderr)
            return 1
        where = (f"pty={target.slave_path} "
                 f"checksums={'required' if spec.require_checksums else 'optional'}")
    holder.append(target)
    if stop[0]:
        target.request_stop()
    try:
        for f in faults:
            target.faults.schedule(f)
        log.info(
            "rbfbot sim: bus=%s %s odrive_fw=%s scenario=%s mode=%s period=%g s node_ids=%s "
            "(right, left) directions=%s watchdog=%s faults=[%s]",
            cfg.transport, where, cfg.odrive_fw, res.config.name, mode, res.period_s,
            tuple(cfg.node_ids), tuple(cfg.directions),
            f"{spec.watchdog_timeout_s:g} s" if spec.watchdog_enabled else "off",
            ", ".join(str(f) for f in faults))
        if isinstance(target, SerialTarget):
            try:
                target.publish_path(args.pty_file)
            except OSError as exc:
                print(f"rbfbot sim: cannot write --pty-file {args.pty_file}: {exc}",
                      file=sys.stderr)
                return 1
        try:
            reason = target.run(args.max_seconds)
        except BusLostError as exc:
            print(f"rbfbot sim: {exc}", file=sys.stderr)
            return 1
        log.info("rbfbot sim: stopping (%s): %s", reason,
                 " ".join(f"{k}={v}" for k, v in target.stats().items()))
        return 0
    finally:
        target.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m sim_target.main``: the ``sim`` options without a subcommand."""
    parser = argparse.ArgumentParser(
        prog="python -m sim_target.main",
        description="Run the SIL target (same options as 'rbfbot sim').")
    add_sim_arguments(parser)
    return run_sim(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
