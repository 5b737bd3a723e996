"""The identity the emulated ODrive boards report: firmware and hardware versions per line.

0.5 is an ODrive v3.6 (56 V) on fw 0.5.6; 0.6 an ODrive Pro (hardware 4.4, variant 58) on
fw 0.6.10. The CAN front-end reports them in Get_Version, the serial one in ``i``, the
endpoint table in its ``flat_endpoints.json`` header.
"""

from __future__ import annotations

from typing import Final

__all__ = ["FIRMWARE_VERSIONS", "HARDWARE_VERSIONS", "firmware_text", "hardware_info_text",
           "hardware_text"]

FIRMWARE_VERSIONS: Final = {"0.5": (0, 5, 6), "0.6": (0, 6, 10)}
"""Firmware line -> (major, minor, revision) the emulated board runs."""
HARDWARE_VERSIONS: Final = {"0.5": (3, 6, 56), "0.6": (4, 4, 58)}
"""Firmware line -> (major, minor, variant) of the emulated board's hardware."""


def firmware_text(fw: str) -> str:
    """The firmware version as text, e.g. ``0.6.10``."""
    return ".".join(str(n) for n in FIRMWARE_VERSIONS[fw])


def hardware_text(fw: str) -> str:
    """The hardware version as ``major.minor.variant``, e.g. ``4.4.58``."""
    return ".".join(str(n) for n in HARDWARE_VERSIONS[fw])


def hardware_info_text(fw: str) -> str:
    """The hardware version as the ASCII ``i`` reply writes it, e.g. ``4.4-58V``."""
    major, minor, variant = HARDWARE_VERSIONS[fw]
    return f"{major}.{minor}-{variant}V"
