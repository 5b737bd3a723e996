"""In-process backend: the controller coupled straight to a plant object.

No bytes, no threads: ``send_torques`` holds the torques, ``sync`` advances the plant one
control period, ``poll`` samples its encoders. The batch scenario runner uses it, through
the same :class:`~hal.interface.WheelDrives` interface as the CAN and serial backends.
"""

from __future__ import annotations

from typing import Protocol

from hal.interface import WheelDrives
from hal.odrive.can_codec import AxisState


class PlantLike(Protocol):
    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None: ...

    def read_encoders(self, dt_s: float) -> tuple[tuple[float, float], tuple[float, float]]: ...


class InProcessDrives(WheelDrives):
    """``signs`` are the drives' direction signs (+1/-1), as mounted on the plant."""

    def __init__(self, plant: PlantLike, period_s: float, signs: tuple[int, int] = (1, 1)
                 ) -> None:
        super().__init__()
        self.plant = plant
        self.period_s = period_s
        self.signs = signs
        self._tau = (0.0, 0.0)
        self._armed = False
        # one encoder estimate and one status per poll, i.e. per control period
        self.state.heartbeat_period_s = self.state.feedback_period_s = period_s

    def connect(self, timeout_s: float) -> None:
        for st in self.state.status:
            st.axis_state = AxisState.IDLE

    def arm(self, timeout_s: float) -> None:
        self._armed = True
        for st in self.state.status:
            st.axis_state = AxisState.CLOSED_LOOP_CONTROL

    def send_torques(self, tau_r_nm: float, tau_l_nm: float) -> None:
        self._tau = (tau_r_nm, tau_l_nm) if self._armed else (0.0, 0.0)
        self.state.stats.sent += 2

    def sync(self, seq: int) -> None:
        self.plant.step(self._tau[0], self._tau[1], self.period_s)

    def poll(self, now_s: float) -> None:
        enc = self.plant.read_encoders(self.period_s)
        for i in (0, 1):
            fb = self.state.feedback[i]
            s = self.signs[i]
            fb.pos_turns, fb.vel_turns_s, fb.stamp_s = s * enc[i][0], s * enc[i][1], now_s
            fb.seq += 1
            st = self.state.status[i]
            st.stamp_s = now_s
            st.seq += 1
        self.state.stats.received += 2

    def disarm(self) -> None:
        self._tau = (0.0, 0.0)
        self._armed = False
        for st in self.state.status:
            st.axis_state = AxisState.IDLE

    def estop(self) -> None:
        self.disarm()

    def close(self) -> None:
        self._armed = False
