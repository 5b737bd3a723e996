"""The transport-agnostic core of the SIL target: two emulated ODrive axes on the plant.

Front-ends (CAN in :mod:`sim_target.frontends.can_target`, serial in
:mod:`sim_target.frontends.serial_target`) decode their wire format and call
:meth:`TargetCore.command` with a callable acting on one
axis; the core applies it after the configured transport delay. :meth:`TargetCore.advance`
moves simulated time: each axis turns its setpoint into a motor torque (its own state
machine, watchdog, control mode and torque limit), the plant integrates, the encoders are
sampled.

Time modes: in lockstep the front-end calls ``advance(period)`` once per sync message; in
real time once per wall-clock deadline of the period (catching up after a late wake-up).
"""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Callable

from sim_target.odrive.axis import AxisConfig, OdriveAxis
from sim_target.odrive.target_spec import CONTROL_MODES, INPUT_MODES, TargetSpec
from sim_target.physics.spec import PlantScenario

BUS_VOLTAGE_V = 24.0
"""Fixed DC bus voltage [V] the emulated drives report."""


class TargetCore:
    """Two emulated axes on the plant; ``fw`` is the emulated firmware line."""

    def __init__(self, res: PlantScenario, spec: TargetSpec, node_ids: tuple[int, int] = (0, 1),
                 directions: tuple[int, int] = (1, -1), fw: str = "0.6") -> None:
        """``directions``: mounting direction of each motor (+1, or -1 when positive motor
        turns roll the wheel backwards), as in the bus file. ``fw``: "0.5" or "0.6"."""
        self.spec = spec
        self.node_ids = node_ids
        self.directions = directions
        self.fw = fw
        self.plant = res.make_plant(directions)
        acfg = AxisConfig(torque_limit_nm=res.true_robot.torque_limit_nm,
                          watchdog_enabled=spec.watchdog_enabled,
                          watchdog_timeout_s=spec.watchdog_timeout_s,
                          watchdog_fed_by_any_command=fw == "0.5",
                          vel_gain_nm_per_turn_s=spec.vel_gain_nm_per_turn_s,
                          vel_integrator_gain_nm_per_turn=spec.vel_integrator_gain_nm_per_turn,
                          vel_limit_turns_s=spec.vel_limit_turns_s,
                          pos_gain=spec.pos_gain,
                          vel_ramp_rate_turns_s2=spec.vel_ramp_rate_turns_s2,
                          torque_ramp_rate_nm_s=spec.torque_ramp_rate_nm_s,
                          traj_vel_limit_turns_s=spec.traj_vel_limit_turns_s,
                          traj_accel_limit_turns_s2=spec.traj_accel_limit_turns_s2,
                          traj_decel_limit_turns_s2=spec.traj_decel_limit_turns_s2,
                          input_filter_bandwidth_hz=spec.input_filter_bandwidth_hz,
                          calibration_time_s=spec.calibration_time_s,
                          initial_control_mode=CONTROL_MODES.index(spec.control_mode),
                          initial_input_mode=INPUT_MODES.index(spec.input_mode),
                          fw=fw)
        self.axes = (OdriveAxis(acfg), OdriveAxis(acfg))
        #: 48-bit serial numbers of the two emulated drives (0.6 discovery).
        self.serial_numbers = (spec.serial_number, spec.serial_number + 1)
        self.t_s = 0.0
        self._pending: list[tuple[float, int, Callable[[OdriveAxis, float], object], int]] = []
        self._seq = itertools.count()
        self.encoders = self.plant.read_encoders(0.0)
        for ax, (pos, vel) in zip(self.axes, self.encoders, strict=True):
            ax.observe_position(pos, vel)
            ax.reboot(0, 0.0)  # power up at the plant's position
        self.steps = 0
        #: DC bus voltage [V] the drives report (Get_Bus_Voltage_Current, ``vbus_voltage``).
        self.bus_voltage_v = BUS_VOLTAGE_V

    def bus_current_a(self, idx: int) -> float:
        """DC bus current [A] of axis index ``idx``: mechanical power / bus voltage.

        ``torque_output * 2 pi * velocity / V`` from the applied motor torque [Nm] and the
        drive-frame velocity [turns/s]; lossless, negative when braking (regeneration).
        """
        vel = self.encoders[idx][1]
        power_w = self.axes[idx].torque_output_nm * 2.0 * math.pi * vel
        return power_w / self.bus_voltage_v

    def reported(self, idx: int) -> tuple[float, float]:
        """Encoder estimate ``(pos turns, vel turns/s)`` axis ``idx`` reports: the plant's
        encoder plus the axis' position offset (Set_Absolute_Position)."""
        pos, vel = self.encoders[idx]
        return pos + self.axes[idx].pos_offset_turns, vel

    def axis_index(self, node_id: int) -> int | None:
        ids = self.node_ids
        return 0 if node_id == ids[0] else 1 if node_id == ids[1] else None

    def command(self, axis: int, fn: Callable[[OdriveAxis, float], object]) -> None:
        """Apply ``fn(axis, now_s)`` after the transport delay (at once when it is 0)."""
        if self.spec.transport_delay_s <= 0.0:
            fn(self.axes[axis], self.t_s)
            return
        due = self.t_s + self.spec.transport_delay_s
        heapq.heappush(self._pending, (due, next(self._seq), fn, axis))

    def _run_due(self) -> None:
        while self._pending and self._pending[0][0] <= self.t_s + 1e-12:
            _, _, fn, axis = heapq.heappop(self._pending)
            fn(self.axes[axis], self.t_s)

    def advance(self, dt_s: float) -> None:
        """Advance simulated time by ``dt_s``: drives -> plant -> encoders."""
        self._run_due()
        (pos_r, vel_r), (pos_l, vel_l) = self.encoders
        self.axes[0].observe_position(pos_r)
        self.axes[1].observe_position(pos_l)
        tr = self.axes[0].update(self.t_s, vel_r)
        tl = self.axes[1].update(self.t_s, vel_l)
        d = self.directions
        pos_r, vel_r, pos_l, vel_l = self.plant.advance(d[0] * tr, d[1] * tl, dt_s)
        self.t_s += dt_s
        self.steps += 1
        self.encoders = ((pos_r, vel_r), (pos_l, vel_l))
        for ax, (pos, vel) in zip(self.axes, self.encoders, strict=True):
            ax.observe_position(pos, vel)
            ax.advance(self.t_s)
