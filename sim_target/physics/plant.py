"""The robot plant: full dynamics, motor torque limits, events on a time line, encoders.

The plant owns physics and its own time ``t_s``. Each :meth:`Plant.step` holds the wheel
torques for one control period and integrates with ``substeps`` RK4 steps.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from firmware_py.core.config import rng
from firmware_py.core.dynamics import Dynamics, State
from firmware_py.core.robot import RobotParams
from sim_target.physics.encoder import Encoder, EncoderSpec
from sim_target.physics.events import EventSpec


@dataclass(frozen=True, slots=True)
class PlantOptions:
    #: Keep the mass-centre offset terms (True) or use the paper's literal linear model.
    offset_terms: bool = True
    #: RK4 steps per control period.
    substeps: int = field(default=2, metadata=rng(1, 1000))


def _clip(x: float, lim: float) -> float:
    return lim if x > lim else -lim if x < -lim else x


class Plant:
    """Differential-drive robot with per-motor torque limits and scheduled events."""

    def __init__(self, params: RobotParams, options: PlantOptions | None = None,
                 events: Sequence[EventSpec] = (), pose: tuple[float, float, float] = (0, 0, 0),
                 velocity: tuple[float, float] = (0.0, 0.0),
                 encoder: EncoderSpec | None = None,
                 encoder_signs: tuple[int, int] = (1, 1)) -> None:
        self.options = options or PlantOptions()
        self.params = params
        self.dynamics = Dynamics(params, self.options.offset_terms)
        self.t_s = 0.0
        self.state: State = (float(pose[0]), float(pose[1]), float(pose[2]),
                             float(velocity[0]), float(velocity[1]), 0.0, 0.0)
        self._pulses = [e for e in events if e.kind in ("force", "wheel_torque")]
        self._payloads = sorted((e for e in events if e.kind == "payload"), key=lambda e: e.at_s)
        spec = encoder or EncoderSpec()
        self.encoders = (Encoder(spec, encoder_signs[0], 0), Encoder(spec, encoder_signs[1], 1))
        self.applied_torque_nm = (0.0, 0.0)
        self.external_force_n = (0.0, 0.0)

    # --- stepping --------------------------------------------------------------------------
    def _apply_due_payloads(self) -> None:
        while self._payloads and self._payloads[0].at_s <= self.t_s + 1e-12:
            e = self._payloads.pop(0)
            self.params = self.params.with_payload(e.mass_kg, e.inertia_kgm2)
            self.dynamics = Dynamics(self.params, self.options.offset_terms)

    def _disturbance(self) -> tuple[float, float, float, float]:
        """(extra tau_R, extra tau_L, F_long, F_lat) acting at the current time."""
        tr = tl = fl = ft = 0.0
        for e in self._pulses:
            if e.active(self.t_s):
                if e.kind == "force":
                    a, b = e.force_body_n
                    fl += a
                    ft += b
                else:
                    tr += e.right_nm
                    tl += e.left_nm
        return tr, tl, fl, ft

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        """Advance ``dt_s`` seconds holding the commanded wheel torques (Nm)."""
        self._apply_due_payloads()
        lim = self.params.torque_limit_nm
        tr, tl = _clip(tau_r_nm, lim), _clip(tau_l_nm, lim)
        self.applied_torque_nm = (tr, tl)
        xr, xl, fl, ft = self._disturbance()
        self.external_force_n = (fl, ft)
        n = self.options.substeps
        h = dt_s / n
        s = self.state
        rk4 = self.dynamics.rk4
        for _ in range(n):
            s = rk4(s, h, tr + xr, tl + xl, fl, ft)
        self.state = s
        self.t_s += dt_s

    # --- outputs ---------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        """(x m, y m, theta rad) of the axle centre A; theta not wrapped."""
        return self.state[0], self.state[1], self.state[2]

    @property
    def body_velocity(self) -> tuple[float, float]:
        """(v m/s, w rad/s)."""
        return self.state[3], self.state[4]

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(wR, wL) in rad/s."""
        r, big_r = self.params.wheel_radius_m, self.params.half_track_m
        v, w = self.state[3], self.state[4]
        return (v + big_r * w) / r, (v - big_r * w) / r

    @property
    def wheel_angles(self) -> tuple[float, float]:
        """(phi_R, phi_L) in rad."""
        return self.state[5], self.state[6]

    def read_encoders(self, dt_s: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """((pos turns, vel turns/s) right, (pos, vel) left) in each drive's direction."""
        wr, wl = self.wheel_speeds
        return (self.encoders[0].sample(self.state[5], wr, dt_s),
                self.encoders[1].sample(self.state[6], wl, dt_s))
