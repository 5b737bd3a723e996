"""The cyclic CAN messages of the emulated drives, scheduled on simulated time.

Which messages are due when (``target`` section of the bus file, :class:`TargetSpec`):

* encoder estimates every ``encoder_period_s`` (0 = every control period; in lockstep they
  go out on every SYNC in any case);
* heartbeats every ``heartbeat_period_s`` (0 disables them, as ODrive's rate setting 0
  does);
* on 0.6, Get_Error, Get_Iq, Get_Temperature, Get_Bus_Voltage_Current, Get_Torques and
  Get_Powers each at its own period (0 = not sent).

Each schedule is due at its first check and then whenever its period of simulated time
has passed. Times in s.
"""

from __future__ import annotations

from collections.abc import Iterator

from hal.odrive import can_codec as codec
from sim_target.frontends.faults import EPS_S
from sim_target.odrive.target_spec import TargetSpec

__all__ = ["CyclicMessages", "Every"]


class Every:
    """A schedule on simulated time: due at the first check, then every ``period_s``
    (always due when ``period_s`` <= 0)."""

    __slots__ = ("period_s", "_next_s")

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._next_s: float | None = None

    def due(self, t_s: float) -> bool:
        """True if an event is due at simulated time ``t_s`` [s] (and book the next one)."""
        if self.period_s <= 0.0:
            return True
        if self._next_s is None:
            self._next_s = t_s + self.period_s
            return True
        if t_s + EPS_S < self._next_s:
            return False
        while self._next_s <= t_s + EPS_S:
            self._next_s += self.period_s
        return True


class CyclicMessages:
    """The schedules of the cyclic messages of one firmware line ``fw``."""

    def __init__(self, spec: TargetSpec, fw: str) -> None:
        self._heartbeat = Every(spec.heartbeat_period_s)
        self._encoder = Every(spec.encoder_period_s)
        self._others: list[tuple[Every, codec.Cmd]] = []
        if fw == codec.FW_06:
            for period, cmd in ((spec.error_period_s, codec.Cmd.GET_ERROR),
                                (spec.iq_period_s, codec.Cmd.GET_IQ),
                                (spec.temperature_period_s, codec.Cmd.GET_TEMPERATURE),
                                (spec.bus_voltage_period_s, codec.Cmd.GET_BUS_VOLTAGE_CURRENT),
                                (spec.torques_period_s, codec.Cmd.GET_TORQUES),
                                (spec.powers_period_s, codec.Cmd.GET_POWERS)):
                if period > 0.0:
                    self._others.append((Every(period), cmd))

    def restart(self) -> None:
        """Start every schedule over: each is due at its next check."""
        self._heartbeat = Every(self._heartbeat.period_s)
        self._encoder = Every(self._encoder.period_s)
        self._others = [(Every(e.period_s), cmd) for e, cmd in self._others]

    def due(self, t_s: float, encoders: bool) -> Iterator[codec.Cmd]:
        """The messages due at simulated time ``t_s`` [s], in sending order: encoder
        estimates (always when ``encoders``), heartbeat, then the others."""
        if encoders or self._encoder.due(t_s):
            yield codec.Cmd.GET_ENCODER_ESTIMATES
        if self._heartbeat.period_s > 0.0 and self._heartbeat.due(t_s):
            yield codec.Cmd.HEARTBEAT
        for every, cmd in self._others:
            if every.due(t_s):
                yield cmd
