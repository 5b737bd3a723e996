"""The transport-agnostic core of the SIL target: two emulated ODrive axes on the plant.

Front-ends (CAN in :mod:`sim_target.can_target`, serial in :mod:`sim_target.serial_target`)
decode their wire format and call :meth:`TargetCore.command` with a callable acting on one
axis; the core applies it after the configured transport delay. :meth:`TargetCore.advance`
moves simulated time: each axis turns its setpoint into a motor torque (its own state
machine, watchdog, control mode and torque limit), the plant integrates, the encoders are
sampled.

Time modes: in lockstep the front-end calls ``advance(period)`` once per sync message; in
real time it calls ``advance`` with the wall-clock time elapsed.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field

from firmware_py.config import rng
from firmware_py.scenario import Resolved
from sim_target.odrive_axis import AxisConfig, OdriveAxis
from sim_target.plant import Plant


@dataclass(frozen=True, slots=True)
class TargetSpec:
    """How the emulated drives behave (config/bus/*.yaml, section ``target``)."""

    watchdog_timeout_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    watchdog_enabled: bool = True
    heartbeat_period_s: float = field(default=0.1, metadata=rng(0.0, 10.0))
    #: Cyclic encoder estimates; 0 = one per control period (lockstep) / on request only.
    encoder_period_s: float = field(default=0.0, metadata=rng(0.0, 10.0))
    transport_delay_s: float = field(default=0.0, metadata=rng(0.0, 1.0))
    vel_gain_nm_per_turn_s: float = field(default=0.5, metadata=rng(0.0, 100.0))
    vel_integrator_gain_nm_per_turn: float = field(default=2.0, metadata=rng(0.0, 1000.0))


class TargetCore:
    def __init__(self, res: Resolved, spec: TargetSpec, node_ids: tuple[int, int] = (0, 1),
                 directions: tuple[int, int] = (1, -1)) -> None:
        """``directions``: mounting direction of each motor (+1, or -1 when positive motor
        turns roll the wheel backwards), as in the bus file."""
        sc = res.scenario
        self.spec = spec
        self.node_ids = node_ids
        self.directions = directions
        self.res = res
        self.plant = Plant(res.true_robot, sc.plant, sc.events, sc.start.pose_rad,
                           sc.start.velocity, sc.encoder, directions)
        acfg = AxisConfig(torque_limit_nm=res.true_robot.torque_limit_nm,
                          watchdog_enabled=spec.watchdog_enabled,
                          watchdog_timeout_s=spec.watchdog_timeout_s,
                          vel_gain_nm_per_turn_s=spec.vel_gain_nm_per_turn_s,
                          vel_integrator_gain_nm_per_turn=spec.vel_integrator_gain_nm_per_turn)
        self.axes = (OdriveAxis(acfg), OdriveAxis(acfg))
        self.t_s = 0.0
        self._pending: list[tuple[float, int, Callable[[OdriveAxis, float], object], int]] = []
        self._seq = itertools.count()
        self.encoders = self.plant.read_encoders(0.0)
        self.steps = 0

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
        (_, vel_r), (_, vel_l) = self.encoders
        tr = self.axes[0].update(self.t_s, vel_r)
        tl = self.axes[1].update(self.t_s, vel_l)
        d = self.directions
        self.plant.step(d[0] * tr, d[1] * tl, dt_s)
        self.t_s += dt_s
        self.steps += 1
        self.encoders = self.plant.read_encoders(dt_s)
        for ax in self.axes:
            ax.advance(self.t_s)
