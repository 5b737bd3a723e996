"""The emulated 0.6 drive's endpoint table, for CAN Simple SDO access (RxSdo / TxSdo).

ODrive 0.6 boards expose their properties over CAN by numeric endpoint id: a host reads
ids and types from the ``flat_endpoints.json`` of the board's firmware version and sends
RxSdo (cmd 0x04: u8 opcode 0 read / 1 write, u16 endpoint id, u8 reserved, then the value)
and gets TxSdo (cmd 0x05: u8 reserved, u16 endpoint id, u8 reserved, then the value) for a
read. The SIL target's ids are its own (the properties of :meth:`OdriveAxis.property_names`
under ``axis0.``, plus ``vbus_voltage``, ``ibus`` and the functions of :data:`FUNCTIONS`,
numbered in sorted order from 1), so a host must use the file this module writes, which
carries the SIL's firmware and hardware versions as ODrive's files do::

    python -m sim_target.odrive.endpoints flat_endpoints.json

Units are those of the properties (turns, turns/s, Nm, A, V).
"""

from __future__ import annotations

import json
import struct
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from sim_target.odrive.axis import OdriveAxis
from sim_target.odrive.identity import firmware_text, hardware_text

__all__ = ["FW_VERSION", "HW_VERSION", "TOP_LEVEL", "Endpoint", "endpoint_table",
           "flat_endpoints", "main"]

FW_VERSION: Final = firmware_text("0.6")
"""Firmware version the emulated 0.6 drive reports (``0.6.10``, as in Get_Version)."""
HW_VERSION: Final = hardware_text("0.6")
"""Hardware version ``product_line.version.variant`` it reports (``4.4.58``, an ODrive Pro)."""

TOP_LEVEL: Final = ("vbus_voltage", "ibus")
"""Board-level properties (read-only) besides the axis ones."""

FUNCTIONS: Final[dict[str, tuple[tuple[str, ...], tuple[str, ...]]]] = {
    "clear_errors": ((), ()),
    "save_configuration": ((), ()),
    "reboot": ((), ()),
    "get_adc_voltage": (("uint8",), ("float",)),
}
"""Function endpoints: name -> (input types, output types). A call is an RxSdo write whose
value field holds the inputs; functions with outputs answer with a TxSdo holding them.
``save_configuration`` saves without rebooting and confirms nothing (as 0.6.10);
``get_adc_voltage`` reads 0 V (no GPIOs are emulated)."""

_INT_TYPES: Final = {
    "current_state": "uint8", "requested_state": "uint8", "procedure_result": "uint8",
    "controller.config.control_mode": "uint8", "controller.config.input_mode": "uint8",
    "error": "uint32", "active_errors": "uint32", "disarm_reason": "uint32",
}
_BOOL_TYPES: Final = frozenset({"controller.trajectory_done", "config.enable_watchdog",
                                "controller.config.enable_torque_mode_vel_limit"})
FORMATS: Final = {"bool": "?", "uint8": "B", "uint32": "I", "float": "f"}
"""struct format of each endpoint type used here."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One endpoint: ``path`` (e.g. ``axis0.controller.config.vel_limit``), its id, type
    (``float``, ``uint8``, ``uint32``, ``bool``) and whether it can be written."""

    path: str
    id: int
    type: str
    writable: bool
    inputs: tuple[str, ...] = ()
    outputs: tuple[str, ...] = ()

    @property
    def struct(self) -> struct.Struct:
        """Little-endian struct of the value."""
        return struct.Struct("<" + FORMATS[self.type])

    @property
    def in_struct(self) -> struct.Struct:
        """Little-endian struct of a function's inputs."""
        return struct.Struct("<" + "".join(FORMATS[t] for t in self.inputs))

    @property
    def out_struct(self) -> struct.Struct:
        """Little-endian struct of a function's outputs."""
        return struct.Struct("<" + "".join(FORMATS[t] for t in self.outputs))


def _type_of(name: str) -> str:
    if name in _BOOL_TYPES:
        return "bool"
    return _INT_TYPES.get(name, "float")


def endpoint_table() -> dict[int, Endpoint]:
    """Endpoint id -> :class:`Endpoint` of the emulated drive (stable: sorted paths)."""
    axis = OdriveAxis()
    rows = [(f"axis0.{name}", _type_of(name), axis.is_property_writable(name))
            for name in axis.property_names()]
    rows += [(name, "float", False) for name in TOP_LEVEL]
    rows += [(name, "function", True) for name in FUNCTIONS]
    table = {}
    for i, (path, typ, w) in enumerate(sorted(rows), start=1):
        ins, outs = FUNCTIONS.get(path, ((), ())) if typ == "function" else ((), ())
        table[i] = Endpoint(path, i, typ, w, ins, outs)
    return table


def flat_endpoints() -> dict[str, object]:
    """The table in the layout of ODrive's ``flat_endpoints.json``."""
    return {
        "fw_version": FW_VERSION,
        "hw_version": HW_VERSION,
        "endpoints": {e.path: _entry(e) for e in endpoint_table().values()},
    }


def _entry(e: Endpoint) -> dict[str, object]:
    if e.type == "function":
        return {"id": e.id, "type": "function",
                "inputs": [{"name": f"arg{k}", "type": t} for k, t in enumerate(e.inputs)],
                "outputs": [{"name": f"ret{k}", "type": t} for k, t in enumerate(e.outputs)]}
    return {"id": e.id, "type": e.type, "access": "rw" if e.writable else "r"}


def main(argv: list[str] | None = None) -> int:
    """Write :func:`flat_endpoints` as JSON to the path given (``-`` = stdout)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m sim_target.odrive.endpoints PATH|-", file=sys.stderr)
        return 2
    text = json.dumps(flat_endpoints(), indent=2, sort_keys=True) + "\n"
    if args[0] == "-":
        sys.stdout.write(text)
    else:
        Path(args[0]).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
