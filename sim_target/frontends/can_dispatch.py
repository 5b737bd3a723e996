"""Frame dispatch of the CAN front-end: what each decoded CAN Simple message does to a drive.

* Requests (Get_*, Heartbeat, encoder estimates...) are answered on the same arbitration
  ID (:mod:`sim_target.frontends.can_replies`).
* Setpoints (Set_Input_Torque / Vel / Pos) pass the one-master rule first; they and the
  other axis commands (Set_Axis_State, Set_Controller_Mode, the limits and gains,
  Set_Absolute_Position, 0.5's Set_Linear_Count, Estop) run on the axis after the
  transport delay; a value the axis refuses is counted in ``rejected_commands``.
* Board commands: Clear_Errors (0.5: the whole board, 0.6: the addressed drive), Reboot
  (0.5: the board, 0.6: the drive; silent for :data:`REBOOT_GAP_S` of simulated time),
  Address / Set_Axis_Node_ID (a new node id), 0.6's RxSdo (endpoint reads answered with
  TxSdo, writes, function calls; ids of :func:`~sim_target.odrive.endpoints.endpoint_table`).
* Messages the firmware accepts but the SIL does not emulate (Set_Axis_Startup_Config,
  Start_Anticogging, Enter_DFU, other opaque ids) get no answer, as an unknown command on
  the firmware, and are counted in ``unknown``; a drive->host payload on one of our IDs
  is not a command (counted in ``ignored``).

Units: turns, turns/s, Nm, A, V, seconds.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING

from hal.odrive import can_codec as codec
from sim_target.frontends.faults import AXIS_NAMES, EPS_S
from sim_target.odrive.axis import OdriveAxis
from sim_target.odrive.endpoints import Endpoint, endpoint_table
from sim_target.odrive.estimate import LINEAR_COUNT_CPR

if TYPE_CHECKING:
    from sim_target.frontends.can_target import CanTarget

__all__ = ["REBOOT_GAP_S", "CanCommands", "axis_action"]

log = logging.getLogger(__name__)

REBOOT_GAP_S = 0.5
"""Simulated time [s] a rebooting drive is silent (no frames sent, frames received ignored)."""

_SETPOINTS = (codec.SetInputTorque, codec.SetInputVel, codec.SetInputPos)
_NOT_EMULATED = (codec.SetAxisStartupConfig, codec.StartAnticogging, codec.EnterDfu,
                 codec.Opaque)

AxisAction = Callable[[OdriveAxis, float], object]


def axis_action(m: codec.CanMessage) -> tuple[str, AxisAction] | None:
    """The name and the axis call of a message that is one call on the addressed axis
    (None for any other message)."""
    c = codec
    if isinstance(m, c.SetInputTorque):
        t = m.torque_nm
        return "Set_Input_Torque", lambda ax, now: ax.set_input_torque(t, now)
    if isinstance(m, c.SetInputVel):
        v, ff = m.vel_turns_s, m.torque_ff_nm
        return "Set_Input_Vel", lambda ax, now: ax.set_input_vel(v, ff, now)
    if isinstance(m, c.SetInputPos):
        p, vff, tff = m.pos_turns, m.vel_ff_turns_s, m.torque_ff_nm
        return "Set_Input_Pos", lambda ax, now: ax.set_input_pos(p, vff, tff, now)
    if isinstance(m, c.SetAxisState):
        st = m.requested_state
        return "Set_Axis_State", lambda ax, now: ax.request_state(st, now)
    if isinstance(m, c.SetControllerMode):
        cm, im = m.control_mode, m.input_mode
        return "Set_Controller_Mode", lambda ax, now: ax.set_controller_mode(cm, im, now)
    if isinstance(m, c.SetLimits):
        vl, cl = m.vel_limit_turns_s, m.current_limit_a
        return "Set_Limits", lambda ax, now: ax.set_limits(vl, cl, now)
    if isinstance(m, c.SetTrajVelLimit):
        tv = m.vel_limit_turns_s
        return "Set_Traj_Vel_Limit", lambda ax, now: ax.set_traj_vel_limit(tv, now)
    if isinstance(m, c.SetTrajAccelLimits):
        a, d = m.accel_limit_turns_s2, m.decel_limit_turns_s2
        return "Set_Traj_Accel_Limits", lambda ax, now: ax.set_traj_accel_limits(a, d, now)
    if isinstance(m, c.SetTrajInertia):
        j = m.inertia_nm_per_turn_s2
        return "Set_Traj_Inertia", lambda ax, now: ax.set_traj_inertia(j, now)
    if isinstance(m, c.SetPosGain):
        g = m.pos_gain
        return "Set_Pos_Gain", lambda ax, now: ax.set_pos_gain(g, now)
    if isinstance(m, c.SetVelGains):
        vg, vi = m.vel_gain, m.vel_integrator_gain
        return "Set_Vel_Gains", lambda ax, now: ax.set_vel_gains(vg, vi, now)
    if isinstance(m, c.SetAbsolutePosition):
        ap = m.pos_turns
        return "Set_Absolute_Position", lambda ax, now: ax.set_absolute_position(ap, now)
    if isinstance(m, c.SetLinearCount):
        turns = m.count / LINEAR_COUNT_CPR
        return "Set_Linear_Count", lambda ax, now: ax.set_absolute_position(turns, now)
    if isinstance(m, c.Estop):
        return "Estop", lambda ax, now: ax.estop(now)
    return None


class CanCommands:
    """Carries out the decoded messages addressed to the drives of ``target``.

    Counts in the target's counters (``requests``, ``unknown``, ``ignored``,
    ``rejected_commands``), sends answers with :meth:`CanTarget.send`, and keeps the
    drives' reboot gaps.
    """

    def __init__(self, target: CanTarget) -> None:
        self._target = target
        self._reboot_until = [float("-inf"), float("-inf")]
        self._endpoints = endpoint_table()

    def rebooting(self, idx: int) -> bool:
        """True while axis index ``idx`` is in its reboot gap."""
        return self._target.core.t_s + EPS_S < self._reboot_until[idx]

    def dispatch(self, idx: int, m: codec.CanMessage | codec.Request, wall_s: float) -> None:
        """Carry out message ``m`` for axis index ``idx``; ``wall_s`` is its receive time [s]
        (for the one-master rule in real time)."""
        t = self._target
        if isinstance(m, codec.Request):
            self.answer(idx, m.cmd)
            return
        if isinstance(m, _SETPOINTS) and not t.masters.setpoint_allowed(
                idx, m, lockstep=t.lockstep, wall_s=wall_s):
            return
        action = axis_action(m)
        if action is not None:
            t.command(idx, *action)
        elif isinstance(m, codec.ClearErrors):
            # 0.5 clears the whole board (odrv.clear_errors()); 0.6 the addressed drive.
            t.clear_errors((0, 1) if t.fw == codec.FW_05 else (idx,), "Clear_Errors")
        elif isinstance(m, codec.Reboot):
            self._reboot(idx, m.action)
        elif isinstance(m, codec.Address):
            if m.serial_number == t.core.serial_numbers[idx]:
                self._set_node_id(idx, m.node_id)
        elif isinstance(m, codec.SetAxisNodeId):
            self._set_node_id(idx, m.node_id)
        elif (isinstance(m, codec.Opaque) and m.cmd == codec.Cmd.RX_SDO
              and t.fw == codec.FW_06):
            self._sdo(idx, m.data)
        elif isinstance(m, _NOT_EMULATED):
            # Accepted by the firmware but not emulated (startup config is a no-op there
            # too): answered as the firmware answers an unknown request, not at all.
            t.unknown += 1
        else:
            # A drive->host payload (Heartbeat, encoder estimates ...) on one of our IDs:
            # our own echo or a second drive with the same node id. Not a command.
            t.ignored += 1

    def answer(self, idx: int, cmd: int) -> None:
        """Answer a request for axis index ``idx`` on the same arbitration ID."""
        t = self._target
        t.requests += 1
        reply = t.replies.reply(idx, cmd)
        if reply is not None:
            t.send(t.node_ids[idx], reply)

    # ----------------------------------------------------------------- board commands

    def _set_node_id(self, idx: int, node_id: int) -> None:
        t = self._target
        if not 0 <= node_id < codec.UNADDRESSED_NODE_ID:
            t.rejected_commands += 1
            return
        ids = list(t.core.node_ids)
        ids[idx] = node_id
        t.core.node_ids = (ids[0], ids[1])
        log.info("%s axis now has node id %d", AXIS_NAMES[idx], node_id)

    def _reboot(self, idx: int, action: int) -> None:
        """0.5 reboots the board (both axes; no action byte), 0.6 the addressed drive."""
        t = self._target
        if action not in (0, 1, 2):
            t.rejected_commands += 1
            return
        core = t.core
        for i in ((0, 1) if t.fw == codec.FW_05 else (idx,)):
            core.axes[i].reboot(action, core.t_s)
            self._reboot_until[i] = core.t_s + REBOOT_GAP_S
        log.info("reboot (action %d) of %s at t=%.4f s", action,
                 "the board" if t.fw == codec.FW_05 else f"the {AXIS_NAMES[idx]} drive",
                 core.t_s)

    # ----------------------------------------------------------------- 0.6 SDO

    def _sdo(self, idx: int, data: bytes) -> None:
        """0.6 RxSdo: read (answered with TxSdo) or write one endpoint of
        :func:`~sim_target.odrive.endpoints.endpoint_table`. Unknown ids, short frames and
        other opcodes get no answer (counted in ``unknown``)."""
        t = self._target
        if len(data) < 4:
            t.unknown += 1
            return
        opcode, eid, _ = struct.unpack_from("<BHB", data)
        ep = self._endpoints.get(eid)
        if ep is None or opcode not in (0, 1):
            t.unknown += 1
            return
        local = ep.path.removeprefix("axis0.")
        if ep.type == "function":
            if opcode != 1 or len(data) < 4 + ep.in_struct.size:
                t.rejected_commands += 1
                return
            self._call(idx, ep)
            return
        if opcode == 0:
            t.requests += 1
            self._send_sdo(idx, eid, ep.struct.pack(self._sdo_value(idx, ep, local)))
            return
        if not ep.writable or len(data) < 4 + ep.struct.size:
            t.rejected_commands += 1
            return
        (raw,) = ep.struct.unpack_from(data, 4)
        text = ("1" if raw else "0") if ep.type == "bool" else repr(raw)
        t.command(idx, f"RxSdo write {ep.path}",
                  lambda ax, now: ax.write_property(local, text, now))

    def _sdo_value(self, idx: int, ep: Endpoint, local: str) -> float | int | bool:
        """The value of endpoint ``ep`` (property ``local`` of axis ``idx``) for a read."""
        core = self._target.core
        if local == "vbus_voltage":
            return core.bus_voltage_v
        if local == "ibus":
            return core.bus_current_a(idx)
        text = core.axes[idx].read_property_exact(local)
        return (text == "1" if ep.type == "bool"
                else float(text) if ep.type == "float" else int(text))

    def _send_sdo(self, idx: int, eid: int, value: bytes) -> None:
        """Send TxSdo for endpoint ``eid`` with the packed ``value``."""
        payload = struct.pack("<BHB", 0, eid, 0) + value
        t = self._target
        t.send(t.node_ids[idx], codec.Opaque(codec.Cmd.TX_SDO, payload.ljust(8, b"\0")))

    def _call(self, idx: int, ep: Endpoint) -> None:
        """Run a function endpoint (see :data:`~sim_target.odrive.endpoints.FUNCTIONS`)."""
        t = self._target
        name = ep.path
        if name == "clear_errors":
            t.clear_errors((idx,), "clear_errors()")
        elif name == "save_configuration":
            t.command(idx, "save_configuration()", lambda ax, now: ax.save_configuration())
        elif name == "reboot":
            self._reboot(idx, 0)
        if ep.outputs:
            t.requests += 1
            outputs = (0.0,) if name == "get_adc_voltage" else ()
            self._send_sdo(idx, ep.id, ep.out_struct.pack(*outputs))
