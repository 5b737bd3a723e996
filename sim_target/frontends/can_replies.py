"""What the emulated drives answer on CAN: the message for each Get_* request.

Requests (remote frames, or the 0.6 data frames of the same command ids) are answered on
the same arbitration ID; the cyclic messages (:mod:`sim_target.frontends.can_periodic`)
are the same messages. Both lines: Heartbeat (0.5 reports ``procedure_result`` 0),
encoder estimates, Iq, bus voltage and current. 0.6 adds Get_Version, Get_Error,
Address, temperatures, torques and powers; 0.5 the motor, encoder, sensorless and
controller error words (always 0), the encoder count (``LINEAR_COUNT_CPR`` counts per
turn), sensorless estimates and the ADC voltage (0 V). A drive whose heartbeats or
feedback were stopped by a fault (:mod:`sim_target.frontends.faults`) answers none.

Units: turns, turns/s, Nm, A, V, deg C.
"""

from __future__ import annotations

from hal.odrive import can_codec as codec
from sim_target.frontends.faults import DriveFaults
from sim_target.odrive.estimate import LINEAR_COUNT_CPR
from sim_target.odrive.identity import FIRMWARE_VERSIONS, HARDWARE_VERSIONS
from sim_target.target_core import TargetCore

__all__ = ["TEMPERATURE_C", "VERSION", "CanReplies"]

_FW = FIRMWARE_VERSIONS[codec.FW_06]
_HW = HARDWARE_VERSIONS[codec.FW_06]
VERSION = codec.GetVersion(protocol_version=2, hw_version_major=_HW[0],
                           hw_version_minor=_HW[1], hw_version_variant=_HW[2],
                           fw_version_major=_FW[0], fw_version_minor=_FW[1],
                           fw_version_revision=_FW[2], fw_version_unreleased=0)
"""What the emulated 0.6 drive answers to Get_Version (an ODrive Pro on fw 0.6.10)."""
TEMPERATURE_C = 25.0
"""FET and motor temperature [deg C] the emulated drives report."""


class CanReplies:
    """The answers of the two drives of ``core`` (firmware line ``core.fw``), as their
    injected ``faults`` leave them."""

    def __init__(self, core: TargetCore, faults: DriveFaults) -> None:
        self.core = core
        self.faults = faults

    def heartbeat(self, idx: int) -> codec.Heartbeat:
        """The Heartbeat of axis index ``idx``."""
        err, state, result, done = self.core.axes[idx].heartbeat()
        if self.core.fw == codec.FW_05:
            return codec.Heartbeat(err, state, 0, done)
        return codec.Heartbeat(err, state, result, done)

    def reply(self, idx: int, cmd: int) -> codec.CanMessage | None:
        """The message axis ``idx`` answers to a request for ``cmd`` (None: no answer)."""
        core, faults = self.core, self.faults
        C = codec.Cmd
        if cmd == C.HEARTBEAT:
            return self.heartbeat(idx) if faults.heartbeats_enabled(idx) else None
        if cmd == C.GET_ENCODER_ESTIMATES:
            return (codec.EncoderEstimates(*faults.feedback(idx))
                    if faults.feedback_enabled(idx) else None)
        if cmd == C.GET_IQ:
            ax = core.axes[idx]
            return codec.Iq(ax.iq_setpoint_a, ax.iq_setpoint_a)
        if cmd == C.GET_BUS_VOLTAGE_CURRENT:
            return codec.BusVoltageCurrent(core.bus_voltage_v, core.bus_current_a(idx))
        if core.fw == codec.FW_06:
            return self._reply_06(idx, cmd)
        return self._reply_05(idx, cmd)

    def _reply_06(self, idx: int, cmd: int) -> codec.CanMessage | None:
        """The answers only 0.6 has."""
        core, ax = self.core, self.core.axes[idx]
        C = codec.Cmd
        if cmd == C.GET_VERSION:
            return VERSION
        if cmd == C.GET_ERROR:
            return codec.GetError(ax.errors, ax.disarm_reason)
        if cmd == C.ADDRESS:
            return codec.Address(core.node_ids[idx], core.serial_numbers[idx])
        if cmd == C.GET_TEMPERATURE:
            return codec.Temperature(TEMPERATURE_C, TEMPERATURE_C)
        if cmd == C.GET_TORQUES:
            return codec.Torques(ax.torque_setpoint_nm, ax.torque_output_nm)
        if cmd == C.GET_POWERS:
            p = core.bus_current_a(idx) * core.bus_voltage_v
            return codec.Powers(p, p)
        return None

    def _reply_05(self, idx: int, cmd: int) -> codec.CanMessage | None:
        """The answers only 0.5 has."""
        C = codec.Cmd
        if cmd == C.GET_MOTOR_ERROR:
            return codec.MotorError(0)
        if cmd == C.GET_ENCODER_ERROR:
            return codec.EncoderError(0)
        if cmd == C.GET_SENSORLESS_ERROR:
            return codec.SensorlessError(0)
        if cmd == C.GET_CONTROLLER_ERROR:
            return codec.ControllerError(0)
        if cmd == C.GET_ENCODER_COUNT:
            pos = self.faults.feedback(idx)[0]
            shadow = max(-(1 << 31), min((1 << 31) - 1, round(pos * LINEAR_COUNT_CPR)))
            return codec.EncoderCount(shadow, shadow % LINEAR_COUNT_CPR)
        if cmd == C.GET_SENSORLESS_ESTIMATES:
            return codec.SensorlessEstimates(*self.faults.feedback(idx))
        if cmd == C.GET_ADC_VOLTAGE:
            return codec.AdcVoltage(0.0)
        return None
