"""The robot plant: full dynamics, motor torque limits, events on a time line, encoders.

The plant owns physics and its own time ``t_s``. Each :meth:`Plant.step` holds the wheel
torques for one control period and integrates with ``substeps`` RK4 steps.
"""

from __future__ import annotations

import math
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
    #: Transport delay in plant steps (= control periods in the runner): the torque
    #: commanded in step k acts in step k + delay_steps; zero torque acts before. The
    #: bus's command and feedback latencies lumped into one (a loop delay of d periods).
    delay_steps: int = field(default=0, metadata=rng(0, 100))


_NO_FORCE = (0.0, 0.0)


def _pulse_loads(e: EventSpec) -> tuple[float, float, float, float]:
    """(F_long N, F_lat N, extra tau_R Nm, extra tau_L Nm) of a pulse event."""
    if e.kind == "force":
        f_long, f_lat = e.force_body_n
        return f_long, f_lat, 0.0, 0.0
    return 0.0, 0.0, e.right_nm, e.left_nm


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
        #: Pulses as (start s, end s, F_long N, F_lat N, extra tau_R Nm, extra tau_L Nm), in
        #: the order of the scenario file, and the window test of EventSpec.active inlined.
        self._pulses: tuple[tuple[float, float, float, float, float, float], ...] = tuple(
            (e.at_s, e.at_s + e.duration_s, *_pulse_loads(e))
            for e in events if e.kind in ("force", "wheel_torque"))
        self._payloads = sorted((e for e in events if e.kind == "payload"), key=lambda e: e.at_s)
        #: Time of the next payload change (inf: none left), so a step tests one float.
        self._next_payload_s = self._payloads[0].at_s if self._payloads else math.inf
        spec = encoder or EncoderSpec()
        self.encoders = (Encoder(spec, encoder_signs[0], 0), Encoder(spec, encoder_signs[1], 1))
        self.applied_torque_nm = (0.0, 0.0)
        self.external_force_n = (0.0, 0.0)
        #: The delay line: torques (R, L) commanded in the last ``delay_steps`` steps, as a
        #: ring of plain floats (no allocation per step); ``_slot`` is the oldest.
        self._delay_r = [0.0] * self.options.delay_steps
        self._delay_l = [0.0] * self.options.delay_steps
        self._slot = 0

    # --- stepping --------------------------------------------------------------------------
    def _apply_due_payloads(self) -> None:
        while self._payloads and self._payloads[0].at_s <= self.t_s + 1e-12:
            e = self._payloads.pop(0)
            self.params = self.params.with_payload(e.mass_kg, e.inertia_kgm2)
            self.dynamics = Dynamics(self.params, self.options.offset_terms)
        self._next_payload_s = self._payloads[0].at_s if self._payloads else math.inf

    def _disturbance(self) -> tuple[float, float, float, float]:
        """(extra tau_R, extra tau_L, F_long, F_lat) acting at the current time."""
        tr = tl = fl = ft = 0.0
        t = self.t_s
        for t0, t1, a, b, er, el in self._pulses:
            if t0 <= t < t1:  # EventSpec.active
                fl += a
                ft += b
                tr += er
                tl += el
        return tr, tl, fl, ft

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        """Advance ``dt_s`` seconds holding the commanded wheel torques (Nm).

        With ``delay_steps`` d > 0, the torques that act are the ones commanded d steps
        before (the delay line). They are clipped to the motor limit, the pulses acting
        at the step's start are added, and the dynamics (eq. 7-10 plus the offset terms)
        advance ``substeps`` RK4 steps
        (:meth:`~firmware_py.core.dynamics.Dynamics.rk4_steps`, plain floats).
        """
        if self._next_payload_s <= self.t_s + 1e-12:
            self._apply_due_payloads()
        if self._delay_r:
            k, dr, dl = self._slot, self._delay_r, self._delay_l
            dr[k], tau_r_nm = tau_r_nm, dr[k]
            dl[k], tau_l_nm = tau_l_nm, dl[k]
            self._slot = k + 1 if k + 1 < len(dr) else 0
        lim = self.params.torque_limit_nm
        tr = lim if tau_r_nm > lim else -lim if tau_r_nm < -lim else tau_r_nm
        tl = lim if tau_l_nm > lim else -lim if tau_l_nm < -lim else tau_l_nm
        self.applied_torque_nm = (tr, tl)
        if self._pulses:
            xr, xl, fl, ft = self._disturbance()
            self.external_force_n = (fl, ft)
            tr, tl = tr + xr, tl + xl
        else:
            fl = ft = 0.0
            self.external_force_n = _NO_FORCE
        n = self.options.substeps
        self.state = self.dynamics.rk4_steps(self.state, dt_s / n, n, tr, tl, fl, ft)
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
