"""Building and running the control daemon from its configuration: the work behind
``rbfbot run`` (:mod:`firmware_py.cli.daemon` has the parsers and imports this module when
``run`` is called, so that ``ctl`` and ``monitor`` start without the daemon and its compiled
kernels)."""

from __future__ import annotations

import dataclasses
import logging
import signal
import time
from collections.abc import Callable
from types import FrameType
from typing import Any

from firmware_py.core.config import ConfigError
from firmware_py.daemon.clock import Clock, SimClock
from firmware_py.daemon.daemon_config import DaemonConfig
from firmware_py.daemon.loop import ControlDaemon, resolve_for_daemon
from firmware_py.daemon.realtime import GcInSlack, apply_realtime, freeze_gc, unfreeze_gc
from firmware_py.scenario.spec import Resolved, load_scenario
from hal.bus_config import BusConfig, load_bus
from hal.errors import HalError
from hal.interface import WheelDrives

__all__ = ["DrivesFactory", "default_drives_factory", "open_drives", "run_daemon"]

log = logging.getLogger("rbfbot.daemon")

#: Builds the (unconnected) drives for a CAN or serial bus file.
DrivesFactory = Callable[[BusConfig, Resolved, DaemonConfig], WheelDrives]


def open_drives(cfg: DaemonConfig, res: Resolved, factory: DrivesFactory | None = None,
                source: str = "<daemon config>") -> tuple[WheelDrives, bool, BusConfig, Any]:
    """(drives, lockstep, bus config, plant or None) for the daemon's transport.

    CAN and serial drives come from ``factory`` (default :func:`default_drives_factory`).

    Raises:
        ConfigError: bad bus file, or the backend refuses the configuration.
        hal.errors.HalError: the transport cannot be opened.
    """
    bus = load_bus(cfg.bus) if cfg.bus else BusConfig(transport="inprocess")
    transport = cfg.transport or bus.transport
    if transport == "inprocess":  # the daemon on a simulated plant in its own process
        from firmware_py.sim.runner import make_inprocess
        from firmware_py.sim.scenario import load_sim_scenario

        sim = resolve_for_daemon(cfg, load_sim_scenario(res.source))
        plant, drives = make_inprocess(sim)
        return drives, True, bus, plant
    if transport != bus.transport:
        bus = dataclasses.replace(bus, transport=transport)
    if cfg.timing != "bus":
        bus = dataclasses.replace(bus, lockstep=cfg.timing == "lockstep")
    if cfg.can_log and transport != "can":
        raise ConfigError(source, "can_log", f"a CAN log needs transport can, not {transport}")
    try:
        drives = (factory or default_drives_factory)(bus, res, cfg)
    except ValueError as exc:
        raise ConfigError(source, "transport", str(exc)) from exc
    return drives, bus.lockstep, bus, None


def default_drives_factory(bus: BusConfig, res: Resolved, cfg: DaemonConfig) -> WheelDrives:
    """CAN or serial drives from :func:`hal.factory.open_drives` (opened, not connected),
    recording the CAN traffic to ``cfg.can_log`` when set."""
    from hal.factory import open_drives as hal_open_drives

    return hal_open_drives(bus, res.period_s, log_path=cfg.can_log or None)


def _open_waiting(cfg: DaemonConfig, res: Resolved, factory: DrivesFactory | None,
                  source: str) -> tuple[WheelDrives, bool, BusConfig, Any]:
    """:func:`open_drives`, retried for ``connect_wait_s`` while the bus cannot be opened
    (e.g. the SIL target's bus server is not up yet), saying what it waits for."""
    deadline = time.monotonic() + cfg.connect_wait_s
    attempt = 0
    while True:
        try:
            return open_drives(cfg, res, factory, source)
        except (OSError, HalError) as exc:
            attempt += 1
            bus = cfg.bus or "the bus"
            if time.monotonic() >= deadline:
                raise HalError(f"cannot open {bus}: {exc}. Is the bus up? For SIL start the "
                               "target first (rbfbot sim --bus can --start-bus-server), or "
                               "check the bus file") from exc
            if attempt == 1 or attempt % 20 == 0:
                log.warning("waiting for %s (%s); retrying for %.0f s more. For SIL, start the "
                            "target: rbfbot sim --bus can --start-bus-server", bus, exc,
                            deadline - time.monotonic())
            time.sleep(0.5)


def run_daemon(cfg: DaemonConfig, factory: DrivesFactory | None = None,
               clock: Clock | None = None, install_signals: bool = True,
               source: str = "<daemon config>") -> int:
    """Build everything from ``cfg`` and run the daemon; returns the exit status.

    Raises:
        ConfigError: see :func:`open_drives` and the scenario loader.
    """
    own = load_scenario(cfg.scenario)
    res = resolve_for_daemon(cfg, own)
    drives, lockstep, bus, plant = _open_waiting(cfg, res, factory, source)
    if plant is None and lockstep and own.scenario.control_rate_hz != cfg.rate_hz:
        log.info("lockstep at %g Hz while scenario %s says %g Hz: the SIL target must run "
                 "at %g Hz too (rbfbot sim --rate-hz %g), since it advances its plant one "
                 "of its own periods per SYNC", cfg.rate_hz, own.scenario.name,
                 own.scenario.control_rate_hz, cfg.rate_hz, cfg.rate_hz)
    truth = (lambda: plant.pose) if plant is not None else None
    if clock is None and lockstep and cfg.lockstep_clock == "simulated":
        clock = SimClock()
    try:
        report = apply_realtime(cfg.realtime)
        daemon = ControlDaemon(cfg, drives, res, clock, lockstep=lockstep,
                               connect_timeout_s=bus.connect_timeout_s,
                               arm_timeout_s=bus.arm_timeout_s, truth=truth,
                               bus_bitrate=bus.can.bitrate if bus.transport == "can" else None)
        daemon.realtime_report = report.as_dict()
        previous: dict[int, Any] = {}

        def on_signal(signum: int, _frame: FrameType | None) -> None:
            daemon.request_stop(f"signal {signal.Signals(signum).name}")

        if install_signals:
            for sig in (signal.SIGTERM, signal.SIGINT):
                previous[sig] = signal.signal(sig, on_signal)
        frozen = False
        try:
            if cfg.realtime.gc_freeze:
                # Before arming: the full collection of freeze_gc takes tens of ms, which
                # between RUNNING and the first cycle would age the feedback into a fault.
                freeze_gc()
                frozen = True
                daemon.gc = GcInSlack(cfg.realtime.gc_slack_us * 1e-6)
                log.info("gc frozen; young-generation collections only in slack")
            daemon.run()  # start, cycles until stopped, shutdown
        finally:
            if frozen:
                unfreeze_gc()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
        log.info("exit status %d", daemon.exit_code)
        return daemon.exit_code
    finally:
        drives.close()
