"""In-process backend: the controller coupled straight to a plant object.

No bytes, no threads: ``send_torques`` holds the torques, ``sync`` advances the plant one
control period and samples its encoders at the end (one reading per period, as the drives
send one: ``PlantLike.advance``, one compiled call), ``poll`` hands that reading on (or
samples the encoders now when no sync came since the last poll). The batch scenario
runner uses it, through the same :class:`~hal.interface.WheelDrives` interface as the CAN
and serial backends.
"""

from __future__ import annotations

from typing import Protocol

from hal.interface import WheelDrives
from hal.odrive.firmware import AxisState


class PlantLike(Protocol):
    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None: ...

    def advance(self, tau_r_nm: float, tau_l_nm: float, dt_s: float
                ) -> tuple[float, float, float, float]:
        """step, then the encoders sampled: (pos_R, vel_R, pos_L, vel_L)."""
        ...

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
        #: The encoder reading taken at the end of the last sync, until a poll takes it.
        self._reading: tuple[float, float, float, float] | None = None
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
        tau_r, tau_l = self._tau
        self._reading = self.plant.advance(tau_r, tau_l, self.period_s)

    def poll(self, now_s: float) -> None:
        reading = self._reading
        if reading is None:
            (pos_r, vel_r), (pos_l, vel_l) = self.plant.read_encoders(self.period_s)
        else:
            pos_r, vel_r, pos_l, vel_l = reading
            self._reading = None
        state = self.state
        sign_r, sign_l = self.signs
        fb_r, fb_l = state.feedback
        fb_r.pos_turns, fb_r.vel_turns_s, fb_r.stamp_s = sign_r * pos_r, sign_r * vel_r, now_s
        fb_l.pos_turns, fb_l.vel_turns_s, fb_l.stamp_s = sign_l * pos_l, sign_l * vel_l, now_s
        fb_r.seq += 1
        fb_l.seq += 1
        st_r, st_l = state.status
        st_r.stamp_s = st_l.stamp_s = now_s
        st_r.seq += 1
        st_l.seq += 1
        state.stats.received += 2

    def disarm(self) -> None:
        self._tau = (0.0, 0.0)
        self._armed = False
        for st in self.state.status:
            st.axis_state = AxisState.IDLE

    def estop(self) -> None:
        self.disarm()

    def close(self) -> None:
        self._armed = False
