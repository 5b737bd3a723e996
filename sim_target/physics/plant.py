"""The robot plant: full dynamics, motor torque limits, events on a time line, encoders.

The plant owns physics and its own time ``t_s``. Each :meth:`Plant.step` holds the wheel
torques for one control period and integrates with ``substeps`` RK4 steps;
:meth:`Plant.advance` also samples the encoders at the end, for the reading of the next
period.

The state (pose, speeds, wheel angles), the torques and force that acted last, the limit,
the pulses and both encoders' blocks are one flat container (the ``P_`` positions below),
on which the kernels :func:`plant_step` and :func:`plant_encoders` run, compiled with
numba when installed (:mod:`firmware_py.core.jit`): a period of the in-process loop is one
compiled call, :func:`plant_advance`. Payload changes and the delay line stay in Python.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_py.core import jit
from firmware_py.core.config import rng
from firmware_py.core.dynamics import Dynamics, State, rk4_body_steps
from firmware_py.core.jit import compiled
from firmware_py.core.robot import RobotParams
from sim_target.physics.encoder import E_SIZE, Encoder, EncoderSpec, encoder_sample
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


# --- the plant's container: the state (x m, y m, theta rad, v m/s, w rad/s, phi_R rad,
# phi_L rad); the torques that acted in the last step, clipped (tau_R, tau_L) Nm; the
# external force of the last step (F_long, F_lat) N; the motor torque limit Nm; the mass
# centre offset d m; the right and the left encoder's blocks; the number of pulses, then
# a row per pulse (start s, end s, F_long N, F_lat N, extra tau_R Nm, extra tau_L Nm)
P_X, P_Y, P_TH, P_V, P_W, P_PR, P_PL = range(7)
P_TR, P_TL, P_FL, P_FT, P_LIM, P_D = range(7, 13)
P_ENC_R = 13
P_ENC_L = P_ENC_R + E_SIZE
P_N_PULSES = P_ENC_L + E_SIZE
P_PULSES = P_N_PULSES + 1


@compiled
def plant_step(q: Any, coef: Any, tau_r_nm: float, tau_l_nm: float, t_s: float,
               dt_s: float, n: int) -> None:
    """One step of :meth:`Plant.step` on the container ``q`` from time ``t_s``: the
    torques clipped to the limit (kept as the applied ones), plus the pulses acting at
    ``t_s`` (their force kept), then ``n`` RK4 steps of ``dt_s / n`` s of the dynamics
    with the coefficients ``coef`` (:func:`~firmware_py.core.dynamics.rk4_body_steps`,
    :meth:`~firmware_py.core.dynamics.Dynamics.rk4_steps`'s inputs formed alike)."""
    lim = q[P_LIM]
    tr = lim if tau_r_nm > lim else -lim if tau_r_nm < -lim else tau_r_nm
    tl = lim if tau_l_nm > lim else -lim if tau_l_nm < -lim else tau_l_nm
    q[P_TR], q[P_TL] = tr, tl
    n_pulses = int(q[P_N_PULSES])
    fl = ft = 0.0
    if n_pulses > 0:
        xr = xl = 0.0
        for j in range(P_PULSES, P_PULSES + 6 * n_pulses, 6):
            if q[j] <= t_s < q[j + 1]:  # EventSpec.active
                fl += q[j + 2]
                ft += q[j + 3]
                xr += q[j + 4]
                xl += q[j + 5]
        tr, tl = tr + xr, tl + xl
    q[P_FL], q[P_FT] = fl, ft
    r = coef[0]
    (q[P_X], q[P_Y], q[P_TH], q[P_V], q[P_W], q[P_PR], q[P_PL]) = rk4_body_steps(
        q[P_X], q[P_Y], q[P_TH], q[P_V], q[P_W], q[P_PR], q[P_PL], dt_s / n, n,
        (tr + tl) / r, coef[1] * (tr - tl) / r, fl, q[P_D] * ft, coef)


@compiled
def plant_encoders(q: Any, coef: Any, dt_s: float) -> tuple[float, float, float, float]:
    """Both encoders sampled at the current state, ``dt_s`` s after the last sample:
    (pos turns, vel turns/s) right, then left, before noise; the wheel speeds
    (v +- R w)/r from the coefficients' r and R."""
    r, big_r = coef[0], coef[1]
    v, w = q[P_V], q[P_W]
    pos_r, vel_r = encoder_sample(q, P_ENC_R, q[P_PR], (v + big_r * w) / r, dt_s)
    pos_l, vel_l = encoder_sample(q, P_ENC_L, q[P_PL], (v - big_r * w) / r, dt_s)
    return pos_r, vel_r, pos_l, vel_l


@compiled
def plant_advance(q: Any, coef: Any, tau_r_nm: float, tau_l_nm: float, t_s: float,
                  dt_s: float, n: int) -> tuple[float, float, float, float]:
    """:func:`plant_step`, then :func:`plant_encoders` at the new state with ``dt_s``."""
    plant_step(q, coef, tau_r_nm, tau_l_nm, t_s, dt_s, n)
    return plant_encoders(q, coef, dt_s)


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
        self.t_s = 0.0
        #: Pulses as (start s, end s, F_long N, F_lat N, extra tau_R Nm, extra tau_L Nm), in
        #: the order of the scenario file (their rows in the container).
        self._pulses: tuple[tuple[float, float, float, float, float, float], ...] = tuple(
            (e.at_s, e.at_s + e.duration_s, *_pulse_loads(e))
            for e in events if e.kind in ("force", "wheel_torque"))
        self._q: Any = jit.buffer_for(plant_step, P_PULSES + 6 * len(self._pulses))
        q = self._q
        q[P_N_PULSES] = float(len(self._pulses))
        for i, row in enumerate(self._pulses):
            for j, v in enumerate(row):
                q[P_PULSES + 6 * i + j] = float(v)
        self.state = (float(pose[0]), float(pose[1]), float(pose[2]), float(velocity[0]),
                      float(velocity[1]), 0.0, 0.0)
        self._set_params(params)
        self._payloads = sorted((e for e in events if e.kind == "payload"), key=lambda e: e.at_s)
        #: Time of the next payload change (inf: none left), so a step tests one float.
        self._next_payload_s = self._payloads[0].at_s if self._payloads else math.inf
        spec = encoder or EncoderSpec()
        self.encoders = (Encoder(spec, encoder_signs[0], 0), Encoder(spec, encoder_signs[1], 1))
        self.encoders[0].bind(q, P_ENC_R)
        self.encoders[1].bind(q, P_ENC_L)
        self._noise = spec.vel_noise_turns_s > 0.0
        self._n = self.options.substeps
        #: The delay line: torques (R, L) commanded in the last ``delay_steps`` steps, as a
        #: ring of plain floats (no allocation per step); ``_slot`` is the oldest.
        self._delay_r = [0.0] * self.options.delay_steps
        self._delay_l = [0.0] * self.options.delay_steps
        self._slot = 0

    # --- parameters and state --------------------------------------------------------------
    def _set_params(self, params: RobotParams) -> None:
        self.params = params
        self.dynamics = Dynamics(params, self.options.offset_terms)
        #: The RK4 kernel's coefficients of :attr:`dynamics`.
        self._coef = self.dynamics._rk4_coef
        self._q[P_LIM] = float(params.torque_limit_nm)
        self._q[P_D] = float(params.com_offset_m)

    @property
    def state(self) -> State:
        """(x m, y m, theta rad, v m/s, w rad/s, phi_R rad, phi_L rad)."""
        q = self._q
        return (float(q[P_X]), float(q[P_Y]), float(q[P_TH]), float(q[P_V]), float(q[P_W]),
                float(q[P_PR]), float(q[P_PL]))

    @state.setter
    def state(self, s: State) -> None:
        q = self._q
        for i in range(7):
            q[P_X + i] = float(s[i])

    @property
    def applied_torque_nm(self) -> tuple[float, float]:
        """(tau_R, tau_L) Nm that acted in the last step (after the delay, clipped)."""
        return float(self._q[P_TR]), float(self._q[P_TL])

    @property
    def external_force_n(self) -> tuple[float, float]:
        """(F_long, F_lat) N of the pulses that acted in the last step."""
        return float(self._q[P_FL]), float(self._q[P_FT])

    # --- stepping --------------------------------------------------------------------------
    def _apply_due_payloads(self) -> None:
        params = self.params
        while self._payloads and self._payloads[0].at_s <= self.t_s + 1e-12:
            e = self._payloads.pop(0)
            params = params.with_payload(e.mass_kg, e.inertia_kgm2)
            self._set_params(params)
        self._next_payload_s = self._payloads[0].at_s if self._payloads else math.inf

    def _delayed(self, tau_r_nm: float, tau_l_nm: float) -> tuple[float, float]:
        """The delay line: store the commanded torques, return the ones d steps old."""
        k, dr, dl = self._slot, self._delay_r, self._delay_l
        dr[k], tau_r_nm = tau_r_nm, dr[k]
        dl[k], tau_l_nm = tau_l_nm, dl[k]
        self._slot = k + 1 if k + 1 < len(dr) else 0
        return tau_r_nm, tau_l_nm

    def step(self, tau_r_nm: float, tau_l_nm: float, dt_s: float) -> None:
        """Advance ``dt_s`` seconds holding the commanded wheel torques (Nm).

        With ``delay_steps`` d > 0, the torques that act are the ones commanded d steps
        before (the delay line). They are clipped to the motor limit, the pulses acting
        at the step's start are added, and the dynamics (eq. 7-10 plus the offset terms)
        advance ``substeps`` RK4 steps (:func:`plant_step`).
        """
        if self._next_payload_s <= self.t_s + 1e-12:
            self._apply_due_payloads()
        if self._delay_r:
            tau_r_nm, tau_l_nm = self._delayed(tau_r_nm, tau_l_nm)
        plant_step(self._q, self._coef, tau_r_nm, tau_l_nm, self.t_s, dt_s, self._n)
        self.t_s += dt_s

    def advance(self, tau_r_nm: float, tau_l_nm: float, dt_s: float
                ) -> tuple[float, float, float, float]:
        """:meth:`step`, then :meth:`read_encoders` with ``dt_s`` at the new state, in one
        compiled call (:func:`plant_advance`): (pos turns, vel turns/s) right, then left."""
        if self._next_payload_s <= self.t_s + 1e-12:
            self._apply_due_payloads()
        if self._delay_r:
            tau_r_nm, tau_l_nm = self._delayed(tau_r_nm, tau_l_nm)
        out = plant_advance(self._q, self._coef, tau_r_nm, tau_l_nm, self.t_s, dt_s, self._n)
        self.t_s += dt_s
        if self._noise:
            enc_r, enc_l = self.encoders
            return out[0], out[1] + enc_r.draw_noise(), out[2], out[3] + enc_l.draw_noise()
        return out

    # --- outputs ---------------------------------------------------------------------------
    @property
    def pose(self) -> tuple[float, float, float]:
        """(x m, y m, theta rad) of the axle centre A; theta not wrapped."""
        q = self._q
        return float(q[P_X]), float(q[P_Y]), float(q[P_TH])

    def pose_buffer(self) -> memoryview | None:
        """(x m, y m, theta rad) as a live byte view of three float64 in the container,
        for ``array("d").frombytes``; None when the container is a list (no numba)."""
        q = self._q
        if isinstance(q, list):
            return None
        return memoryview(q)[P_X:P_TH + 1].cast("B")

    @property
    def body_velocity(self) -> tuple[float, float]:
        """(v m/s, w rad/s)."""
        return float(self._q[P_V]), float(self._q[P_W])

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(wR, wL) in rad/s."""
        r, big_r = self.params.wheel_radius_m, self.params.half_track_m
        v, w = self.body_velocity
        return (v + big_r * w) / r, (v - big_r * w) / r

    @property
    def wheel_angles(self) -> tuple[float, float]:
        """(phi_R, phi_L) in rad."""
        return float(self._q[P_PR]), float(self._q[P_PL])

    def read_encoders(self, dt_s: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """((pos turns, vel turns/s) right, (pos, vel) left) in each drive's direction,
        sampled now, ``dt_s`` s after the last sample (:func:`plant_encoders`)."""
        pos_r, vel_r, pos_l, vel_l = plant_encoders(self._q, self._coef, dt_s)
        if self._noise:
            vel_r += self.encoders[0].draw_noise()
            vel_l += self.encoders[1].draw_noise()
        return (pos_r, vel_r), (pos_l, vel_l)
