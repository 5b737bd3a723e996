"""Typed errors of the hardware-abstraction layer (python-can style hierarchy)."""

from __future__ import annotations


class HalError(Exception):
    """Base of every HAL error."""


class DriveConnectError(HalError):
    """A drive did not show up (no heartbeat / no answer) within the timeout."""


class DriveArmError(HalError):
    """A drive did not reach closed-loop control (its heartbeat says why)."""


class DriveFault(HalError):
    """A drive reports an error in its heartbeat, or its heartbeat was lost."""


class BusError(HalError):
    """The transport failed (CAN bus error, serial port gone, remote server lost)."""


class HalTimeout(HalError):
    """Feedback or an answer did not arrive in time."""
