"""Build the wheel-drive backend a bus configuration asks for."""

from __future__ import annotations

import os

from hal.bus_config import BusConfig
from hal.interface import WheelDrives

__all__ = ["open_drives"]


def open_drives(bus: BusConfig, period_s: float, *, serial_port: str | None = None,
                can_channel: str | None = None,
                log_path: str | os.PathLike[str] | None = None) -> WheelDrives:
    """Open (but do not connect or arm) the backend for ``bus.transport``.

    Args:
        bus: The bus configuration.
        period_s: Nominal control period, s.
        serial_port: Overrides ``bus.serial.port`` (serial transport only).
        can_channel: Overrides ``bus.can.channel`` (CAN transport only), e.g. the URL of a
            :class:`~hal.can_remote_server.RemoteBusServer`.
        log_path: CAN log file (``.asc`` or candump ``.log``); CAN transport only.

    Returns:
        An :class:`~hal.odrive.can_backend.OdriveCanDrives` or
        :class:`~hal.odrive.serial_backend.OdriveSerialDrives`.

    Raises:
        ValueError: ``transport`` is ``inprocess`` (build :class:`~hal.inprocess.InProcessDrives`
            with its plant instead), unknown, or an option does not apply to it.
        hal.errors.BusError: the transport cannot be opened.
    """
    transport = bus.transport
    if transport == "can":
        if serial_port is not None:
            raise ValueError("serial_port given for a CAN bus configuration")
        from hal.odrive.can_backend import OdriveCanDrives

        return OdriveCanDrives(bus, period_s, channel=can_channel, log_path=log_path)
    if transport == "serial":
        if can_channel is not None:
            raise ValueError("can_channel given for a serial bus configuration")
        if log_path is not None:
            raise ValueError("log_path (a CAN log) is only supported for transport 'can'")
        from hal.odrive.serial_backend import OdriveSerialDrives

        return OdriveSerialDrives(bus, period_s, port=serial_port)
    if transport == "inprocess":
        raise ValueError("transport 'inprocess' needs a plant object: construct "
                         "hal.inprocess.InProcessDrives(plant, period_s) directly "
                         "(firmware_py.sim.runner.make_inprocess does)")
    raise ValueError(f"unknown transport {transport!r}; expected 'can', 'serial' or 'inprocess'")
