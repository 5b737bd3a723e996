"""CAN Simple addressing: the 11-bit arbitration ID, its node and command ids, our SYNC ID.

The arbitration ID is ``node_id << 5 | cmd_id``: node_id 0..63 (each motor axis is its own
node), cmd_id 0..31 (:class:`Cmd`). Our lockstep SYNC uses the CANopen SYNC ID 0x080
(:data:`SYNC_ID`, arithmetically node 4, cmd 0) and is bus-wide (:data:`BROADCAST_NODE`).
"""

from __future__ import annotations

from enum import IntEnum
from typing import Final

from hal.odrive.codec_errors import FrameError

__all__ = ["BROADCAST_NODE", "MAX_CMD_ID", "MAX_NODE_ID", "SYNC_ID", "UNADDRESSED_NODE_ID",
           "Cmd", "arbitration_id", "split_id"]

MAX_NODE_ID: Final = 63
MAX_CMD_ID: Final = 31
MAX_ARBITRATION_ID: Final = 0x7FF
"""Largest standard (11-bit) arbitration ID."""
SYNC_ID: Final = 0x080
"""Arbitration ID of our lockstep SYNC frame (CANopen SYNC ID; equals node 4, cmd 0)."""
BROADCAST_NODE: Final = -1
"""Node id ``decode`` reports for bus-wide frames (SYNC)."""
UNADDRESSED_NODE_ID: Final = 0x3F
"""0.6: node id of a drive without an address, and of the Address discovery request."""


class Cmd(IntEnum):
    """CAN Simple command ids (the low 5 bits of the arbitration ID).

    Names follow 0.6 where the lines share an id; the 0.5 names are aliases.
    """

    GET_VERSION = 0x00
    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03
    GET_MOTOR_ERROR = 0x03
    RX_SDO = 0x04
    GET_ENCODER_ERROR = 0x04
    TX_SDO = 0x05
    GET_SENSORLESS_ERROR = 0x05
    ADDRESS = 0x06
    SET_AXIS_NODE_ID = 0x06
    SET_AXIS_STATE = 0x07
    SET_AXIS_STARTUP_CONFIG = 0x08
    GET_ENCODER_ESTIMATES = 0x09
    GET_ENCODER_COUNT = 0x0A
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_POS = 0x0C
    SET_INPUT_VEL = 0x0D
    SET_INPUT_TORQUE = 0x0E
    SET_LIMITS = 0x0F
    START_ANTICOGGING = 0x10
    SET_TRAJ_VEL_LIMIT = 0x11
    SET_TRAJ_ACCEL_LIMITS = 0x12
    SET_TRAJ_INERTIA = 0x13
    GET_IQ = 0x14
    GET_TEMPERATURE = 0x15
    GET_SENSORLESS_ESTIMATES = 0x15
    REBOOT = 0x16
    GET_BUS_VOLTAGE_CURRENT = 0x17
    CLEAR_ERRORS = 0x18
    SET_ABSOLUTE_POSITION = 0x19
    SET_LINEAR_COUNT = 0x19
    SET_POS_GAIN = 0x1A
    SET_VEL_GAINS = 0x1B
    GET_TORQUES = 0x1C
    GET_ADC_VOLTAGE = 0x1C
    GET_POWERS = 0x1D
    GET_CONTROLLER_ERROR = 0x1D
    ENTER_DFU_MODE = 0x1F


def check_node_id(node_id: int) -> int:
    """Return ``node_id`` if it is 0..63, else raise :class:`FrameError` ``"node"``."""
    if not 0 <= node_id <= MAX_NODE_ID:
        raise FrameError("node", f"node_id {node_id!r} not in 0..{MAX_NODE_ID}")
    return node_id


def arbitration_id(node_id: int, cmd_id: int) -> int:
    """Return the 11-bit arbitration ID ``node_id << 5 | cmd_id``.

    Raises :class:`FrameError` (reason ``"node"``) unless 0 <= node_id <= 63 and
    0 <= cmd_id <= 31.
    """
    check_node_id(node_id)
    if not 0 <= cmd_id <= MAX_CMD_ID:
        raise FrameError("node", f"cmd_id {cmd_id!r} not in 0..{MAX_CMD_ID}")
    return (node_id << 5) | cmd_id


def split_id(arb_id: int) -> tuple[int, int]:
    """Split an 11-bit arbitration ID into ``(node_id, cmd_id)``.

    Raises :class:`FrameError` (reason ``"unknown_id"``) for IDs outside 0..0x7FF.
    """
    if not 0 <= arb_id <= MAX_ARBITRATION_ID:
        raise FrameError("unknown_id", f"arbitration id {arb_id!r} is not an 11-bit id")
    return arb_id >> 5, arb_id & 0x1F
