"""The batch runner's compiled kernel: one fused loop per robot, compiled with numba.

A **second implementation** of the closed loop, for speed only. The single modules stay
the definition; this mirrors them operation by operation, in the same order, so robot i
of a kernel batch gives the numbers of ``run_scenario(scenarios[i])`` to 1e-9 in every
column (``tests/unit/test_batch_jit.py``). One control period of one robot, stage by
stage, each stage one function below and the module it mirrors:

    read encoders (quantise, filter, noise)     :mod:`sim_target.physics.encoder`
    odometry, eq. (2) at the midpoint heading   :mod:`firmware_py.control.odometry`
    reference sample at t                       :mod:`firmware_py.control.references`
    Kanayama's law (the kinematic law, eq. 4-6  :mod:`firmware_py.control.kanayama`
      replaced by Kanayama's tracking law)
    wheel-speed / acceleration limits, X_d'     :mod:`firmware_py.control.stack`,
                                                :mod:`firmware_py.control.filters`
    RBF law, eq. (12), (22), sigma leak,        :mod:`firmware_py.control.rbf_torque`
      projection, the learnt input gain         :mod:`firmware_py.control.gain_identifier`
      rho_hat (identifier or gradient law)
      | stable or literal PD                    :mod:`firmware_py.control.pd_torque`
    finite guard and saturation                 :mod:`firmware_py.control.torque_guard`
    plant step: delay line, torque limits,      :mod:`sim_target.physics.plant`,
      pulses, payloads, RK4 of eq. (7)-(10)     :mod:`firmware_py.core.dynamics`
      with the offset terms

and the streamed figures of :func:`~firmware_py.sim.batch.run_batch` (RMS
position error after settling, maximum error, peak torque) or the full record.

Where it departs from the single modules' arithmetic (each by a few ulp per operation;
the measured difference from the single runs, every column of the test batches of
``tests/unit/test_batch_jit.py`` over 3 s, is below 2e-14, five orders under the 1e-9
asked):

- **Small rotations instead of cos and sin.** The RK4 stages' headings differ from the
  step's start heading theta by d = h/2 w, h/2 w_2, h w_3, and the next step's by
  h/6 (w + 2 w_2 + 2 w_3 + w_4); their cos and sin are (cos theta, sin theta) rotated by
  d, with cos d and sin d from their Taylor series (:func:`_rotate`). The odometry's
  midpoint and new heading are rotated the same way by dtheta/2 and dtheta, and Kanayama's
  cos(e_theta), sin(e_theta) come from the cos and sin of theta_r and theta. Fresh cos
  and sin of both headings every :data:`REANCHOR` periods keep the rounding from
  accumulating. So a robot-period evaluates about 2/64 cos/sin pairs instead of
  3 + 4 ``substeps``, and 6 exp (the RBF units); the identifier adds 2 tanh.
- The wheel angles' RK4 slopes are summed before the division by r (as
  :mod:`sim_target.physics.batch_plant` does); e_theta itself (the wrapped angle) is
  formed only for the record.
- **Multiplications by reciprocals** instead of the divisions by the run's constants on
  the loop's chain: 1/r (wheel speeds, RK4 inputs and wheel angles), 1/D (odometry),
  1/2pi (the encoders' velocity), 1/cpr (after the floor: exact for a power of two),
  1/(tau + dt) (the filtered derivatives). x * (1/c) is within an ulp of x/c (two
  roundings instead of one). The encoders' turns = sign phi/2pi is still divided: it
  is floored to counts, where a changed ulp could move a count.
- **Fused multiply-add**: the stages are compiled with numba's ``fastmath={'contract'}``
  (LLVM may fuse a * b + c into one operation rounded once) and nothing else of
  fastmath: NaN, inf and signed zeros keep their IEEE meaning, so the finite guards
  (``math.isfinite``, ``isnan``) act as in the single modules. A fused operation
  rounds once where the single modules round twice: a half-ulp per operation.

Of these only an encoder count could make a difference beyond rounding: a floored
position whose argument lies within a few ulp of a count boundary (about 1e-11 of the
samples at 8192 counts per turn over metres of travel) could be counted one count off
the single run's, as the wheel angle's few-ulp difference of the RK4's summed slopes
already could; the tests would see it as a 1e-4 difference in a pose column.

- **exp and tanh of** :mod:`firmware_py.core.lane_math` (the RBF units, the identifier's
  tanh): within 1 ulp of libm's exp and 2 ulp of its tanh (98.8 % and 92.5 % equal),
  written so that a loop over lanes of them vectorises.
- **numpy's error model**: a float division by zero gives inf or NaN instead of raising
  (Python's check is a branch in every division, which keeps a loop scalar). Every
  divisor on the loop is a validated setting (r, D, the limits) or guarded as in the
  single modules.

Of these only an encoder count could make a difference beyond rounding: a floored
position whose argument lies within a few ulp of a count boundary (about 1e-11 of the
samples at 8192 counts per turn over metres of travel) could be counted one count off
the single run's, as the wheel angle's few-ulp difference of the RK4's summed slopes
already could; the tests would see it as a 1e-4 difference in a pose column.

**Layout for speed: robots in lanes** (:func:`_group`). :data:`LANES` = 16 robots advance
together, one per lane: every quantity of their state is a lane array (structure of
arrays), and every stage of the period is a loop over the lanes that calls the scalar
stage function above on each lane (inlined: ``inline='always'``). LLVM vectorises those
loops, four robots per AVX2 instruction. For that a loop must have no call (hence
lane_math's exp and tanh, and the series rotation without its libm branch:
:func:`_rotate_series`), no branch that differs between lanes (selects: both sides formed,
one kept), no division check (the error model), and loads and stores that LLVM can prove
apart (every lane array is a row of one buffer: see :func:`_group`). What happens to one
robot now and then is a scalar pass over the lanes after the vector one: a payload
change, a pulse, the delay line, the identifier's restart and block end
(:func:`_ident_solve` on the robot's row of ``G_`` columns: filters, block sums, the
pending block, R and theta_hat of both channels, the Cholesky work space), the
projection; a heading increment of 1/64 rad or more (never in these runs) runs that
stage again for the whole group with libm's cos and sin (:func:`_odometry`,
:func:`_rk4`, from copies of their inputs). The identifier does the single form's
operations in its order; its constants (a = dt/(tau + dt), the gate's information
excitation^2 T) are formed as the single form forms them. The groups are split over the
threads (``parallel``).

Measured (lemniscate, the default law with the identifier, N = 1000, 2 s, this 2-core
machine; the robot-major kernel before it, each robot's period in scalar locals, at
04eaaf0; processes alternated, three rounds): one thread 236-246 ns per robot-period
before, 94-139 (mostly 94-99) with the lanes; two threads 119-131 ns wall per
robot-period before, 47-82 (mostly 47-52) now, i.e. about 8.4e3 robot-s/s before and
2.0e4 now. Also tried and not adopted: the plant's rows indexed directly in one array
of their own instead of views (``pz[Z_X, ln]``, which LLVM's vectoriser remarks asked
for): one thread 100-109 against 93-96 ns, two threads 54-81 against 47-67.

**Several robots in flight did not pay** (measured, not adopted, in the robot-major
kernel before the lanes). To let the out-of-order core overlap independent robots'
dependency chains, the period body was run for 2 or 4 robots per loop iteration in scalar
code, whole periods one after the other or interleaved stage by stage: 0.9-1.04x. With
about 80 state and 67 constant floats per robot against 16 vector registers, and the
libm calls clobbering them all, a fifth of that loop's instructions were stack moves,
and a second robot doubled them. The lanes pay because they are SIMD: one instruction
does four robots' operation, and the state lives in L1-resident rows instead of
registers.

Not implemented (:class:`KernelUnsupported`; ``run_batch(engine="auto")`` then falls
back to numpy): the positioning PD, computed torque, and any setting the kernel does not
know (a new field of a law's settings that is not at its default).

numba is optional (the ``fast`` extra: ``pip install -e '.[fast]'``). Without it this
module still imports (:data:`AVAILABLE` is False) and :func:`run_kernel` raises
:class:`NumbaMissing`. The compiled code is cached (``cache=True``, in the folder
versioned by the kernels' sources, :mod:`firmware_py.core.jit`), so only the first run
after an install or an edit compiles.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.control.filters import filtered_derivative
from firmware_py.control.gain_identifier import (
    COULOMB_V_M_S,
    COULOMB_W_RAD_S,
    RIDGE,
    SOLVE_PERIOD_S,
)
from firmware_py.control.kanayama import KanayamaGains, kanayama_speeds, reference_feedforward
from firmware_py.control.pd_torque import PdConfig, pd_torques
from firmware_py.control.rbf_torque import RbfConfig
from firmware_py.control.registry import KINEMATIC_LAWS, TORQUE_LAWS
from firmware_py.control.stack import LimitsConfig, limit_speeds
from firmware_py.control.torque_guard import guard_equation
from firmware_py.core import jit
from firmware_py.core.dynamics import Dynamics
from firmware_py.core.lane_math import exp_lanes, tanh_lanes
from firmware_py.sim.scenario import SimScenario
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.plant import Plant, PlantOptions

try:  # the optional extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None

__all__ = ["AVAILABLE", "INSTALL", "KernelRun", "KernelUnsupported", "NumbaMissing",
           "check_supported", "compile_kernel", "compile_notice", "run_kernel", "warm"]

#: numba imports: the kernel can run.
AVAILABLE = numba is not None
#: How to get numba.
INSTALL = "pip install -e '.[fast]'"

TWO_PI = 2.0 * math.pi
#: |d| below which cos d and sin d come from their Taylor series (see :func:`_rotate`).
ROTATE_TAYLOR_MAX = 1.0 / 64.0
#: Steps per kernel call: the encoder noise and the shared reference of a block are
#: formed between calls (the noise from each encoder's own generator, as the plant draws it).
BLOCK = 1024
#: Periods between fresh cos and sin of the headings (rotated by each increment between).
REANCHOR = 64
#: Robots advanced together, one per lane of each stage's loop (see :func:`_group`).
LANES = 16
#: Rows of :func:`_group`'s lane buffers: float, integer and flag lane arrays.
LANE_ROWS, LANE_INT_ROWS, LANE_FLAG_ROWS = 174, 9, 5

# Torque laws and reference kinds as the kernel's integer codes.
LAW_RBF, LAW_PD_STABLE, LAW_PD_LITERAL = 0, 1, 2
REF_KINDS = {"setpoint": 0, "lemniscate": 1, "lemniscate_bernoulli": 2, "sinusoid": 3,
             "circle": 4}

# --- columns of the per-robot parameter array (N, P_COLS), constant over a run ----------
(P_R, P_TRACK, P_BIG_R, P_KX, P_KY, P_KTH, P_WHEEL_LIM, P_ACCEL, P_TAU_XD, P_TAU_LIM,
 P_IV, P_IW, P_K0, P_K1, P_B00, P_B01, P_B10, P_B11, P_GAIN, P_KEEP, P_BOUND,
 P_KV, P_KVD, P_KW, P_KWD, P_TAU_PD,
 P_CX, P_CY, P_AMP, P_OMEGA, P_SPEED,
 P_PLANT_LIM, P_SIGN_R, P_SIGN_L, P_CPR, P_ENC_TAU, P_NOISY,
 # the learnt input gain rho_hat: the law (RHO_OFF, RHO_IDENT, RHO_GRADIENT), the
 # gradient law's rates, projection and gate, the identifier's settings and gate
 P_RHO_LAW, P_RHO_GV, P_RHO_GW, P_RHO_LO, P_RHO_HI, P_RHO_GATE_V, P_RHO_GATE_W,
 P_ID_TAU, P_ID_FORGET, P_ID_MIN_V, P_ID_MIN_W, P_ID_BV, P_ID_BW, P_ID_LIM,
 P_ID_GATE_V, P_ID_GATE_W) = range(53)
P_COLS = 53
# --- columns of the per-robot state array (N, S_COLS), carried from call to call --------
(S_X, S_Y, S_TH, S_V, S_W, S_PR, S_PL,                   # plant: pose, speeds, wheels
 S_OX, S_OY, S_OTH, S_OV, S_OW, S_COS, S_SIN,            # odometry, cos/sin of theta
 S_PREV_R, S_PREV_L, S_VF_R, S_VF_L,                     # encoders: last turns, filters
 S_VD_PREV, S_XD_PA, S_XD_PB, S_XD_DA, S_XD_DB,          # limits, the X_d' filter
 S_PD_PA, S_PD_PB, S_PD_DA, S_PD_DB,                     # the PD's error filter
 S_N2, S_T_PLANT,                                        # |W|_F^2, the plant's clock
 S_SQ_SUM, S_ERR_MAX, S_TAU_MAX,                         # the streamed figures
 S_APPLIED_R, S_APPLIED_L,                               # the motors' last torques
 S_PCOS, S_PSIN) = range(36)                             # cos, sin of the plant's theta
S_COLS = 36
# --- columns of the per-robot integer array (N, I_COLS) --------------------------------
(I_DELAY, I_SLOT, I_PULSE_0, I_PULSE_1, I_COEF_0, I_PAY_0, I_PAY_1, I_PAYLOADS,
 I_UPDATES) = range(9)
I_COLS = 9
# --- columns of the shared reference table (steps, F_COLS) -----------------------------
F_X, F_Y, F_VR, F_TURN, F_HEADING, F_COS_H, F_SIN_H = range(7)
F_COLS = 7
# --- columns of the per-robot identifier state (N, G_COLS): GainIdentifier's fields ----
(G_RHO_V, G_RHO_W, G_PRIMED, G_UV, G_UW, G_XV, G_XW, G_H, G_N, G_PEND_H, G_PEND_N,
 G_INFO_V, G_INFO_W) = range(13)
G_P = 13              # psi at the last step (6): v, w^2, tanh_v, w, v w, tanh_w
G_Q = G_P + 6         # filter states (9): F[psi] (6), F[1], F[u_v], F[u_w]
G_SUM = G_Q + 9       # block sums (11): the nine filter states, y_v, y_w
G_PEND = G_SUM + 11   # the block before (11), pending
G_R_V = G_PEND + 11   # R of each channel, packed lower triangle (15)
G_R_W = G_R_V + 15
G_TH_V = G_R_W + 15   # theta_hat of each channel (5)
G_TH_W = G_TH_V + 5
G_L = G_TH_W + 5      # work space: the Cholesky factor (15) and the step (5)
G_D = G_L + 15
G_COLS = G_D + 5
# The learnt input gain's laws as the kernel's codes (P_RHO_LAW).
RHO_OFF, RHO_IDENT, RHO_GRADIENT = 0, 1, 2
#: Record columns (:data:`firmware_py.sim.runner.COLUMNS`): 20.
N_COLUMNS = 20


class KernelUnsupported(ValueError):
    """The scenarios use something the kernel does not implement (the serial engine runs
    them)."""


class NumbaMissing(ImportError):
    """The kernel was asked for, but numba is not installed."""

    def __init__(self) -> None:
        super().__init__(f"engine 'jit' needs numba, which is not installed: {INSTALL}")


# ------------------------------------------------------------------------------------------
# What the kernel supports
# ------------------------------------------------------------------------------------------
_KNOWN = {
    # settings the kernel implements, per settings class; any other field must be at its
    # default (so a new option of a law is refused by name instead of being ignored)
    RbfConfig: {"gain_k", "centres", "widths", "learning_rate", "initial_weight", "sigma",
                "weight_bound", "paper_sign", "gain_adapt", "gain_rate_v", "gain_rate_w",
                "gain_min", "gain_max", "gain_gate_v_m_s", "gain_gate_w_rad_s", "gain_law",
                "gain_id_tau_s", "gain_id_forget_s", "gain_id_excitation_v_m_s2",
                "gain_id_excitation_w_rad_s2", "gain_id_gate_v_m_s", "gain_id_gate_w_rad_s"},
    PdConfig: {"form", "kv", "kvd", "kw", "kwd", "deriv_tau_s"},
    KanayamaGains: {"kx", "ky", "kth"},
    LimitsConfig: {"torque_nm", "wheel_speed_rad_s", "accel_m_s2"},
    PlantOptions: {"offset_terms", "substeps", "delay_steps"},
    EncoderSpec: {"counts_per_rev", "vel_noise_turns_s", "vel_filter_tau_s", "seed"},
}
#: Top-level fields of a controller file that are not a law's section.
_CONTROLLER_OWN = {"kinematic", "torque", "xd_dot_tau_s", "limits"}


def _controller_known() -> set[str]:
    """The fields of a controller file the kernel reads or may ignore: its own, and every
    registered law's section (only the chosen laws act), read from the registry."""
    sections = {e.section for e in (*KINEMATIC_LAWS.values(), *TORQUE_LAWS.values())}
    return _CONTROLLER_OWN | sections


def lanes_refusal(kinematic: str, torque: str) -> str | None:
    """Why the kernel cannot run these laws (None: it can), from the registry's ``lanes``."""
    for kind, name, table in (("kinematic", kinematic, KINEMATIC_LAWS),
                              ("torque", torque, TORQUE_LAWS)):
        if not table[name].lanes:
            have = ", ".join(n for n, e in table.items() if e.lanes)
            return (f"{kind} law {name!r} has no lanes kernel (it has {have}); "
                    f"--engine serial runs it robot by robot")
    return None


def _check_known(obj: Any, what: str) -> None:
    """Every field of ``obj`` the kernel does not implement is at its default."""
    known = _KNOWN[type(obj)]
    for f in dataclasses.fields(obj):
        if f.name in known:
            continue
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()
        else:
            default = dataclasses.MISSING
        if getattr(obj, f.name) != default:
            raise KernelUnsupported(f"{what}.{f.name} is not implemented by the kernel")


def check_supported(scs: Sequence[SimScenario]) -> None:
    """Raise :class:`KernelUnsupported` unless the kernel implements every robot's laws,
    settings, reference kind and plant options (the robots' shared shape is checked by
    the batch runner)."""
    known = _controller_known()
    for i, s in enumerate(scs):
        c = s.controller
        where = f"robot {i}"
        why = lanes_refusal(c.kinematic, c.torque)
        if why is not None:
            raise KernelUnsupported(f"{where}: {why}")
        for f in dataclasses.fields(c):
            if f.name not in known:
                raise KernelUnsupported(f"{where}: controller setting {f.name!r}")
        for entry in (KINEMATIC_LAWS[c.kinematic], TORQUE_LAWS[c.torque]):
            _check_known(getattr(c, entry.section), f"{where}: {entry.section}")
        _check_known(c.limits, f"{where}: limits")
        if s.scenario.reference.kind not in REF_KINDS:
            raise KernelUnsupported(f"{where}: reference kind {s.scenario.reference.kind!r}")
        _check_known(s.plant.config.plant, f"{where}: plant")
        _check_known(s.plant.config.encoder, f"{where}: encoder")


# ------------------------------------------------------------------------------------------
# The compiled stages
# ------------------------------------------------------------------------------------------
def _jit(**kw: Any) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """numba.njit with ``kw``, ``fastmath={'contract'}`` only (fused multiply-add; no
    flag that changes NaN, inf or signed zeros: see the module doc) and numpy's error
    model (a float division by zero gives inf or NaN as IEEE says instead of raising:
    Python's ZeroDivisionError check is a branch in every division, which stops a loop
    over lanes from vectorising; every divisor of the loop is a validated setting or is
    guarded, as in the single modules); the plain function where numba is missing (never
    called then: see run_kernel)."""
    def wrap(f: Callable[..., Any]) -> Callable[..., Any]:
        if numba is None:
            return f
        return numba.njit(cache=jit.CACHE, fastmath={"contract"}, error_model="numpy",
                          **kw)(f)
    return wrap


_prange = numba.prange if numba is not None else range


# 1/n! of the cos and sin series of :func:`_rotate`, rounded
_C4, _C6, _C8 = 1.0 / 24.0, 1.0 / 720.0, 1.0 / 40320.0
_S3, _S5, _S7, _S9 = 1.0 / 6.0, 1.0 / 120.0, 1.0 / 5040.0, 1.0 / 362880.0


@_jit(inline='always')
def _rotate_series(c: float, s: float, d: float) -> tuple[float, float]:
    """(cos(a + d), sin(a + d)) from (c, s) = (cos a, sin a) by the Taylor series of cos d
    and sin d (good for |d| < ROTATE_TAYLOR_MAX: see :func:`_rotate`); no branch, so a
    loop over lanes of it vectorises."""
    d2 = d * d
    cd = 1.0 - d2 * (0.5 - d2 * (_C4 - d2 * (_C6 - d2 * _C8)))
    sd = d * (1.0 - d2 * (_S3 - d2 * (_S5 - d2 * (_S7 - d2 * _S9))))
    return c * cd - s * sd, s * cd + c * sd


@_jit(inline='always')
def _small(d: float) -> bool:
    """|d| < ROTATE_TAYLOR_MAX: the series of :func:`_rotate_series` holds."""
    return -ROTATE_TAYLOR_MAX < d < ROTATE_TAYLOR_MAX


@_jit()
def _rotate(c: float, s: float, d: float) -> tuple[float, float]:
    """(cos(a + d), sin(a + d)) from (c, s) = (cos a, sin a): the rotation by d rad.

    For |d| < ROTATE_TAYLOR_MAX = 1/64, cos d = 1 - d^2/2 + d^4/24 - d^6/720 + d^8/8!
    and sin d = d - d^3/6 + d^5/120 - d^7/7! + d^9/9! (:func:`_rotate_series`): the first
    omitted terms, d^10/10! < 1e-24 and d^11/11! < 1e-27 relative to d, are far below an
    ulp. Otherwise libm's. The coefficients are rounded reciprocals, multiplied (d2 *
    (1/8!), not d2/8!: no division on the heading's chain); they round differently only
    in terms below 1e-19 of the result.
    """
    if _small(d):
        return _rotate_series(c, s, d)
    cd, sd = math.cos(d), math.sin(d)
    return c * cd - s * sd, s * cd + c * sd


@_jit(inline='always')
def _rot(c: float, s: float, d: float, series: bool) -> tuple[float, float]:
    """:func:`_rotate_series` if ``series`` (the caller checks |d|), else :func:`_rotate`."""
    if series:
        return _rotate_series(c, s, d)
    return _rotate(c, s, d)


@_jit(inline='always')
def _encoder(phi: float, omega: float, sign: float, cpr: float, inv_cpr: float,
             sign_turn: float, k_f: float, vel_f: float, first: bool) -> tuple[float, float]:
    """One wheel's (position turns, filtered velocity turns/s) as Encoder.sample: turns =
    floor(sign phi/2pi cpr)/cpr (cpr > 0), vel_f += (vel - vel_f) k_f (k_f = min(1,
    dt/tau), 0 for no filter; the first sample sets it), vel = sign omega/2pi formed as
    omega (sign/2pi) (sign_turn); the noise is added by the caller. The division by cpr
    is a multiplication by inv_cpr = 1/cpr (exact for a power of two)."""
    turns = sign * phi / TWO_PI
    if cpr > 0.0:
        turns = np.floor(turns * cpr) * inv_cpr
    vel = omega * sign_turn
    if first or k_f == 0.0:
        vel_f = vel
    else:
        vel_f += (vel - vel_f) * k_f
    return turns, vel_f


@_jit(inline='always')
def _odometry(pos_r: float, pos_l: float, vel_r: float, vel_l: float, prev_r: float,
              prev_l: float, x: float, y: float, th: float, c: float, s: float, r: float,
              inv_track: float, primed: bool, series: bool
              ) -> tuple[float, float, float, float, float, float, float, bool]:
    """Odometry.update: ds = r (dphi_R + dphi_L)/2, dtheta = r (dphi_R - dphi_L)/D (eq. 2),
    integrated at the midpoint heading theta + dtheta/2 (rotated from (c, s) = cos, sin of
    theta); v, w from the wheel speeds. Wheel input in turns, turns/s. Returns (x m, y m,
    theta rad, cos theta, sin theta, v m/s, w rad/s, ok), cos and sin rotated by dtheta
    (by the series alone if ``series``; ok: then |dtheta| was small enough for it). The
    division by D is a multiplication by inv_track = 1/D."""
    ok = True
    if primed:
        d_r = (pos_r - prev_r) * TWO_PI
        d_l = (pos_l - prev_l) * TWO_PI
        ds = 0.5 * r * (d_r + d_l)
        dth = r * (d_r - d_l) * inv_track
        ok = _small(dth)
        cm, sm = _rot(c, s, 0.5 * dth, series)
        x += ds * cm
        y += ds * sm
        th += dth
        c, s = _rot(c, s, dth, series)
    v = 0.5 * r * (vel_r * TWO_PI + vel_l * TWO_PI)
    w = r * (vel_r * TWO_PI - vel_l * TWO_PI) * inv_track
    return x, y, th, c, s, v, w, ok


@_jit()
def _reference(kind: int, cx: float, cy: float, a: float, w: float, speed: float,
               t: float) -> tuple[float, float, float, float, float, float]:
    """Reference.sample at t s: (x, y m, x', y' m/s, x'', y'' m/s^2) of each kind."""
    if kind == 0:  # setpoint
        return cx, cy, 0.0, 0.0, 0.0, 0.0
    if kind == 1:  # Gerono lemniscate
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2, c2 = math.sin(2 * w * t), math.cos(2 * w * t)
        return (cx + a * sn, cy + 0.5 * a * s2, a * w * cs, a * w * c2, -a * w * w * sn,
                -2.0 * a * w * w * s2)
    if kind == 2:  # Bernoulli lemniscate, D = 1 + sin^2(W t)
        sn, cs = math.sin(w * t), math.cos(w * t)
        s2 = sn * sn
        d = 1.0 + s2
        return (cx + a * cs / d, cy + a * sn * cs / d,
                a * w * (-sn * (3.0 - s2)) / (d * d), a * w * (1.0 - 3.0 * s2) / (d * d),
                a * w * w * cs * (-3.0 + 12.0 * s2 - s2 * s2) / (d * d * d),
                a * w * w * sn * cs * (6.0 * s2 - 10.0) / (d * d * d))
    if kind == 3:  # sinusoid
        sn, cs = math.sin(w * t), math.cos(w * t)
        return cx + speed * t, cy + a * sn, speed, a * w * cs, 0.0, -a * w * w * sn
    sn, cs = math.sin(w * t), math.cos(w * t)  # circle
    return (cx + a * sn, cy + a * (1.0 - cs), a * w * cs, a * w * sn, -a * w * w * sn,
            a * w * w * cs)


@_jit()
def _feedforward(dx: float, dy: float, ddx: float, ddy: float
                 ) -> tuple[float, float, float, float, float]:
    """(v_r m/s, w_r rad/s, theta_r rad, cos theta_r, sin theta_r) of a reference sample:
    v_r = |(x', y')|, theta_r and w_r by the kinematic law's own
    :func:`~firmware_py.control.kanayama.reference_feedforward`."""
    vr = math.hypot(dx, dy)
    heading, turn = reference_feedforward(dx, dy, ddx, ddy, vr)
    return vr, turn, heading, math.cos(heading), math.sin(heading)


@_jit()
def _reference_table(kind: int, cx: float, cy: float, a: float, w: float, speed: float,
                     k0: int, n_k: int, dt: float, out: np.ndarray) -> None:
    """The shared reference of steps k0 .. k0 + n_k - 1 (t = k dt) into ``out`` (F_ cols)."""
    for j in range(n_k):
        x, y, dx, dy, ddx, ddy = _reference(kind, cx, cy, a, w, speed, (k0 + j) * dt)
        vr, turn, heading, ch, sh = _feedforward(dx, dy, ddx, ddy)
        out[j, F_X], out[j, F_Y], out[j, F_VR], out[j, F_TURN] = x, y, vr, turn
        out[j, F_HEADING], out[j, F_COS_H], out[j, F_SIN_H] = heading, ch, sh


@_jit()
def _wrap(a: float) -> float:
    """wrap_angle: a into [-pi, pi) (Python's floored modulo)."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w


@_jit(inline='always')
def _kanayama(x: float, y: float, c: float, s: float, rx: float, ry: float, vr: float,
              turn: float, ch: float, sh: float, kx: float, ky: float, kth: float
              ) -> tuple[float, float, float]:
    """Kanayama's law, :func:`~firmware_py.control.kanayama.kanayama_speeds`, with cos e_th
    and sin e_th of e_th = theta_r - theta formed from (ch, sh) = cos, sin theta_r and
    (c, s) = cos, sin theta (no libm call in the lanes). Returns (v_d, w_d, e_x)."""
    ce = ch * c + sh * s
    se = sh * c - ch * s
    vd, wd, ex, _ = kanayama_speeds(rx - x, ry - y, c, s, ce, se, vr, turn, kx, ky, kth)
    return vd, wd, ex


@_jit(inline='always')
def _derivative(a: float, b: float, pa: float, pb: float, da: float, db: float,
                tau: float, den: float, primed: bool) -> tuple[float, float]:
    """FilteredDerivativePair's step on a lane: each channel
    :func:`~firmware_py.control.filters.filtered_derivative` with den = tau + dt, the
    first sample (or dt <= 0, den = 0 here) keeping the previous values."""
    if not primed or den == 0.0:
        return da, db
    return (filtered_derivative(a, pa, da, tau, den),
            filtered_derivative(b, pb, db, tau, den))


@_jit(inline='always')
def _clip(x: float, lim: float) -> float:
    """x clipped to [-lim, lim], as guard_torques and Plant.step write it."""
    return lim if x > lim else -lim if x < -lim else x


@_jit(inline='always')
def _guard(tr: float, tl: float, lim: float) -> tuple[float, float]:
    """:func:`~firmware_py.control.torque_guard.guard_torques`: a non-finite torque
    zeroes both, then each clipped to +-lim Nm."""
    tr, tl, _ = guard_equation(tr, tl, lim)
    return tr, tl


@_jit(inline='always')
def _ident_applied(tau_r: float, tau_l: float, lim: float, bv: float, bw: float
                   ) -> tuple[float, float]:
    """GainIdentifier.applied: the commanded torques saturated as by the guard (a
    non-finite one zeroes both), as u = Bu U in the nominal units: returns (u_v, u_w) =
    (bv (tau_R + tau_L), bw (tau_R - tau_L))."""
    if not (math.isfinite(tau_r) and math.isfinite(tau_l)):
        tau_r = tau_l = 0.0
    tau_r, tau_l = _clip(tau_r, lim), _clip(tau_l, lim)
    return bv * (tau_r + tau_l), bw * (tau_r - tau_l)


@_jit(inline='always')
def _ident_tick(g: np.ndarray, r0: int, t0: int, info: int, z0: float, z1: float,
                z2: float, z3: float, z4: float, y: float, h: float, lam: float) -> None:
    """gain_identifier._Channel.tick on the channel whose R starts at column r0, theta_hat
    at t0 and I_beta at ``info`` of ``g``: R <- lam R + h z z^T + (1 - lam) RIDGE I,
    theta_hat += R^-1 (h z eps + (1 - lam) RIDGE (theta0 - theta_hat)) by the Cholesky
    factor (work space G_L, G_D), I_beta = the last pivot squared."""
    eps = y - (z0 * g[t0] + z1 * g[t0 + 1] + z2 * g[t0 + 2] + z3 * g[t0 + 3]
               + z4 * g[t0 + 4])
    prior = (1.0 - lam) * RIDGE
    he = h * eps
    z = (z0, z1, z2, z3, z4)
    for i in range(5):
        ti = r0 + i * (i + 1) // 2
        for j in range(i):
            g[ti + j] = lam * g[ti + j] + h * z[i] * z[j]
        g[ti + i] = lam * g[ti + i] + h * z[i] * z[i] + prior
    for i in range(4):
        g[G_D + i] = he * z[i] - prior * g[t0 + i]
    g[G_D + 4] = he * z4 + prior * (1.0 - g[t0 + 4])
    for i in range(5):  # Cholesky R = L L^T, packed
        ti = i * (i + 1) // 2
        for j in range(i + 1):
            tj = j * (j + 1) // 2
            s = g[r0 + ti + j]
            for k in range(j):
                s -= g[G_L + ti + k] * g[G_L + tj + k]
            if j == i:
                if s <= 0.0:  # cannot happen with R >= RIDGE I; keep theta_hat
                    return
                g[G_L + ti + i] = math.sqrt(s)
            else:
                g[G_L + ti + j] = s / g[G_L + tj + j]
    for i in range(5):  # forward L c = g
        ti = i * (i + 1) // 2
        s = g[G_D + i]
        for k in range(i):
            s -= g[G_L + ti + k] * g[G_D + k]
        g[G_D + i] = s / g[G_L + ti + i]
    for i in range(4, -1, -1):  # back L^T Delta = c
        s = g[G_D + i]
        for k in range(i + 1, 5):
            s -= g[G_L + k * (k + 1) // 2 + i] * g[G_D + k]
        g[G_D + i] = s / g[G_L + i * (i + 1) // 2 + i]
    for i in range(5):
        g[t0 + i] += g[G_D + i]
    last = g[G_L + 14]
    g[info] = last * last


@_jit()
def _ident_solve(g: np.ndarray, forget: float, min_v: float, min_w: float, lo: float,
                 hi: float) -> None:
    """The end of a block of GainIdentifier.step on robot i's row ``g`` (the block's sums
    G_SUM, its length G_H s and samples G_N stored there by the caller): the pending
    block's least squares (GainIdentifier._solve: R, theta_hat of each channel by
    :func:`_ident_tick` with lam = exp(-h/forget)) and rho_hat = 1/beta clipped to
    [lo, hi] where I_beta >= min; then this block pending, the sums zeroed. Not inlined:
    it runs once a block (SOLVE_PERIOD_S), the period loop stays short."""
    if g[G_PEND_N] != 0.0:  # commit the pending block: the least squares, rho_hat
        h = g[G_PEND_H]
        m = 1.0 / g[G_PEND_N]
        lam = math.exp(-h / forget)
        c = g[G_PEND + 6] * m
        _ident_tick(g, G_R_V, G_TH_V, G_INFO_V, g[G_PEND] * m, g[G_PEND + 1] * m, c,
                    g[G_PEND + 2] * m, g[G_PEND + 7] * m, g[G_PEND + 9] * m, h, lam)
        _ident_tick(g, G_R_W, G_TH_W, G_INFO_W, g[G_PEND + 3] * m, g[G_PEND + 4] * m, c,
                    g[G_PEND + 5] * m, g[G_PEND + 8] * m, g[G_PEND + 10] * m, h, lam)
        b = g[G_TH_V + 4]
        if g[G_INFO_V] >= min_v and b > 0.0:
            r = 1.0 / b
            g[G_RHO_V] = lo if r < lo else (hi if r > hi else r)
        b = g[G_TH_W + 4]
        if g[G_INFO_W] >= min_w and b > 0.0:
            r = 1.0 / b
            g[G_RHO_W] = lo if r < lo else (hi if r > hi else r)
    for k in range(11):  # hold this block for one block
        g[G_PEND + k] = g[G_SUM + k]
        g[G_SUM + k] = 0.0
    g[G_PEND_H], g[G_PEND_N] = g[G_H], g[G_N]
    g[G_H] = 0.0
    g[G_N] = 0.0


@_jit(inline='always')
def _rk4_step(x: float, y: float, th: float, c1: float, s1: float, v: float, w: float,
              pr: float, pl: float, h: float, u_v: float, u_w: float, f_long: float,
              dfl: float, inv_r: float, big_r: float, inv_m: float, inv_j: float, fv: float,
              fw: float, md: float, series: bool
              ) -> tuple[float, float, float, float, float, float, float, float, float, bool]:
    """One classical RK4 step of h s of eq. (7)-(10) with the offset terms,

        v' = ((tR + tL)/r - (2 K1/r^2) v + M d w^2 + F_long) / M'
        w' = (R (tR - tL)/r - (2 K1 R^2/r^2) w - M d v w + d F_lat) / J'
        x' = v cos theta, y' = v sin theta, theta' = w, phi_R,L' = (v +- R w)/r,

    inputs held: u_v = (tR + tL)/r, u_w = R (tR - tL)/r, dfl = d F_lat (see :func:`_rk4`).
    (c1, s1) = (cos theta, sin theta) come in and go out with the state: every stage's and
    the next step's cos and sin are rotations of them by the heading increment
    (:func:`_rotate`). The wheel angles' slopes are summed before the division by r:
    phi_R += h/6 (S_v + R S_w)/r with S = k1 + 2 k2 + 2 k3 + k4 (as BatchPlant); every
    division by r is a multiplication by inv_r = 1/r. With ``series`` every rotation is
    the series alone (no branch: a loop over lanes vectorises), and ok says whether every
    increment was small enough for it.
    Returns (x, y, theta, cos theta, sin theta, v, w, phi_R, phi_L, ok)."""
    hh = 0.5 * h
    c6 = h / 6.0
    a_v = (u_v - fv * v + md * w * w + f_long) * inv_m
    a_w = (u_w - fw * w - md * v * w + dfl) * inv_j
    v2, w2 = v + hh * a_v, w + hh * a_w
    c2, s2 = _rot(c1, s1, hh * w, series)
    b_v = (u_v - fv * v2 + md * w2 * w2 + f_long) * inv_m
    b_w = (u_w - fw * w2 - md * v2 * w2 + dfl) * inv_j
    v3, w3 = v + hh * b_v, w + hh * b_w
    c3, s3 = _rot(c1, s1, hh * w2, series)
    c_v = (u_v - fv * v3 + md * w3 * w3 + f_long) * inv_m
    c_w = (u_w - fw * w3 - md * v3 * w3 + dfl) * inv_j
    v4, w4 = v + h * c_v, w + h * c_w
    c4, s4 = _rot(c1, s1, h * w3, series)
    d_v = (u_v - fv * v4 + md * w4 * w4 + f_long) * inv_m
    d_w = (u_w - fw * w4 - md * v4 * w4 + dfl) * inv_j
    x = x + c6 * (v * c1 + 2.0 * (v2 * c2) + 2.0 * (v3 * c3) + v4 * c4)
    y = y + c6 * (v * s1 + 2.0 * (v2 * s2) + 2.0 * (v3 * s3) + v4 * s4)
    sum_v = v + 2.0 * v2 + 2.0 * v3 + v4
    sum_w = w + 2.0 * w2 + 2.0 * w3 + w4
    dth = c6 * sum_w
    th = th + dth
    ok = _small(hh * w) & _small(hh * w2) & _small(h * w3) & _small(dth)
    c1, s1 = _rot(c1, s1, dth, series)
    rw = big_r * sum_w
    pr = pr + c6 * (sum_v + rw) * inv_r
    pl = pl + c6 * (sum_v - rw) * inv_r
    v = v + c6 * (a_v + 2.0 * b_v + 2.0 * c_v + d_v)
    w = w + c6 * (a_w + 2.0 * b_w + 2.0 * c_w + d_w)
    return x, y, th, c1, s1, v, w, pr, pl, ok


@_jit(inline='always')
def _rk4_inputs(tau_r: float, tau_l: float, f_lat: float, inv_r: float, big_r: float,
                d: float) -> tuple[float, float, float]:
    """The inputs :func:`_rk4_step` holds: (u_v, u_w, dfl) = ((tR + tL)/r, R (tR - tL)/r,
    d F_lat), the divisions by r multiplications by inv_r."""
    return (tau_r + tau_l) * inv_r, big_r * (tau_r - tau_l) * inv_r, d * f_lat


@_jit()
def _rk4(x: float, y: float, th: float, c1: float, s1: float, v: float, w: float, pr: float,
         pl: float, h: float, n: int, tau_r: float, tau_l: float, f_long: float,
         f_lat: float, inv_r: float, big_r: float, inv_m: float, inv_j: float, fv: float,
         fw: float, md: float, d: float
         ) -> tuple[float, float, float, float, float, float, float, float, float]:
    """Dynamics.rk4_steps: ``n`` steps of :func:`_rk4_step` (libm's cos and sin for a
    large heading increment). Returns (x, y, theta, cos theta, sin theta, v, w, phi_R,
    phi_L)."""
    u_v, u_w, dfl = _rk4_inputs(tau_r, tau_l, f_lat, inv_r, big_r, d)
    for _ in range(n):
        x, y, th, c1, s1, v, w, pr, pl, _ok = _rk4_step(x, y, th, c1, s1, v, w, pr, pl, h,
                                                        u_v, u_w, f_long, dfl, inv_r,
                                                        big_r, inv_m, inv_j, fv, fw, md,
                                                        False)
    return x, y, th, c1, s1, v, w, pr, pl


@_jit(inline='always')
def _pulses(t: float, i0: int, i1: int, pulses: np.ndarray
            ) -> tuple[float, float, float, float]:
    """Plant._disturbance: the sums (extra tau_R Nm, extra tau_L Nm, F_long N, F_lat N) of
    the pulses rows i0 .. i1 - 1 (t0, t1, F_long, F_lat, tau_R, tau_L) acting at t."""
    tr = tl = fl = ft = 0.0
    for q in range(i0, i1):
        if pulses[q, 0] <= t < pulses[q, 1]:  # EventSpec.active
            fl += pulses[q, 2]
            ft += pulses[q, 3]
            tr += pulses[q, 4]
            tl += pulses[q, 5]
    return tr, tl, fl, ft


@_jit(inline='always')
def _delay(tau_r: float, tau_l: float, ring: np.ndarray, i: int, slot: int, d: int
           ) -> tuple[float, float, int]:
    """The delay line of Plant.step: the torques commanded ``d`` steps ago (0 before the
    first), the new ones kept in robot i's ring. Returns (tau_R, tau_L, next slot)."""
    if d == 0:
        return tau_r, tau_l, slot
    old_r, old_l = ring[i, slot, 0], ring[i, slot, 1]
    ring[i, slot, 0], ring[i, slot, 1] = tau_r, tau_l
    return old_r, old_l, slot + 1 if slot + 1 < d else 0


@_jit(inline='always')
def _record(rec: np.ndarray, j: int, i: int, row: tuple[float, ...]) -> None:
    """Row j of robot i of the record: the runner's 20 columns (runner.COLUMNS)."""
    for c in range(N_COLUMNS):
        rec[j, i, c] = row[c]


@_jit(inline='always')
def _lane(buf: np.ndarray, q: int, a: np.ndarray, col: int, b: int, m: int
          ) -> tuple[np.ndarray, int]:
    """Row q of ``buf`` filled with column ``col`` of rows b .. b + m - 1 of ``a`` (the
    lanes past m repeat row b: they are computed, never stored, as every lane loop has
    LANES turns); returns it and the next free row."""
    out = buf[q]
    for ln in range(LANES):
        out[ln] = a[b + ln if ln < m else b, col]
    return out, q + 1


@_jit(inline='always')
def _row(buf: np.ndarray, q: int) -> tuple[np.ndarray, int]:
    """Row q of ``buf`` (a lane array) and the next free row."""
    return buf[q], q + 1


@_jit(inline='always')
def _store(a: np.ndarray, col: int, b: int, m: int, lanes: np.ndarray) -> None:
    """Lanes 0 .. m - 1 back into column ``col`` of rows b .. b + m - 1 of ``a``."""
    for ln in range(m):
        a[b + ln, col] = lanes[ln]


@_jit()
def _group(b: int, m: int, k0: int, n_k: int, dt: float, settle: float, law: int,
           ref_kind: int, shared_ref: bool, record: bool, substeps: int, prm: np.ndarray,
           ist: np.ndarray, st: np.ndarray, gst: np.ndarray, centres: np.ndarray,
           weights: np.ndarray, ring: np.ndarray, pulses: np.ndarray, coefs: np.ndarray,
           pay_at: np.ndarray, noise: np.ndarray, ref: np.ndarray, rec: np.ndarray) -> None:
    """Steps k0 .. k0 + n_k - 1 of robots b .. b + m - 1 (m <= LANES; rows 0 .. n_k - 1 of
    the block's ``noise``, ``ref``, ``rec``), one robot per lane: each quantity of the
    state is a lane array (one float per robot), loaded from the robots' rows, the
    periods run, stored back. One period is the pipeline of the module doc, stage by
    stage; each stage is a loop over the lanes with no branch that differs between lanes
    (selects instead), so that LLVM vectorises it (four robots per AVX2 instruction); it
    runs over m rounded up to a multiple of 4 lanes (a group of one robot computes 4, not
    16: 523-551 against 1487-1620 ns per robot-period, N = 1; N = 1000 the same).
    What happens to one robot now and then (a payload change, a pulse, the identifier's
    block end or restart, the projection, a large heading increment) is a scalar pass
    over the lanes that need it, after the vector pass.

    Every lane array is a row of one of three buffers (floats, integers, flags), taken in
    order by :func:`_lane` and :func:`_row`, rather than an array of its own: rows of one
    object at constant distances, which LLVM's alias analysis can tell apart; separate
    arrays it cannot, and a loop touching dozens of them needs more run-time alias
    checks than it makes. (The module doc has the measured figures.)"""
    zf = np.empty((LANE_ROWS, LANES))
    zi = np.empty((LANE_INT_ROWS, LANES), dtype=np.int64)
    zb = np.empty((LANE_FLAG_ROWS, LANES), dtype=np.bool_)
    q = qi = qb = 0  # the next free row of each
    # constants, a lane array each
    r_n, q = _lane(zf, q, prm, P_R, b, m)
    track, q = _lane(zf, q, prm, P_TRACK, b, m)
    big_r_n, q = _lane(zf, q, prm, P_BIG_R, b, m)
    kx, q = _lane(zf, q, prm, P_KX, b, m)
    ky, q = _lane(zf, q, prm, P_KY, b, m)
    kth, q = _lane(zf, q, prm, P_KTH, b, m)
    wheel_max, q = _lane(zf, q, prm, P_WHEEL_LIM, b, m)
    accel, q = _lane(zf, q, prm, P_ACCEL, b, m)
    tau_xd, q = _lane(zf, q, prm, P_TAU_XD, b, m)
    tau_lim, q = _lane(zf, q, prm, P_TAU_LIM, b, m)
    sign_r, q = _lane(zf, q, prm, P_SIGN_R, b, m)
    sign_l, q = _lane(zf, q, prm, P_SIGN_L, b, m)
    cpr, q = _lane(zf, q, prm, P_CPR, b, m)
    enc_tau, q = _lane(zf, q, prm, P_ENC_TAU, b, m)
    noisy, q = _lane(zf, q, prm, P_NOISY, b, m)
    plant_lim, q = _lane(zf, q, prm, P_PLANT_LIM, b, m)
    rho_law, q = _lane(zf, q, prm, P_RHO_LAW, b, m)
    rho_lo, q = _lane(zf, q, prm, P_RHO_LO, b, m)
    rho_hi, q = _lane(zf, q, prm, P_RHO_HI, b, m)
    gate_v, q = _lane(zf, q, prm, P_ID_GATE_V, b, m)
    gate_w, q = _lane(zf, q, prm, P_ID_GATE_W, b, m)
    id_lim, q = _lane(zf, q, prm, P_ID_LIM, b, m)
    id_bv, q = _lane(zf, q, prm, P_ID_BV, b, m)
    id_bw, q = _lane(zf, q, prm, P_ID_BW, b, m)
    rho_gate_v, q = _lane(zf, q, prm, P_RHO_GATE_V, b, m)
    rho_gate_w, q = _lane(zf, q, prm, P_RHO_GATE_W, b, m)
    iv, q = _lane(zf, q, prm, P_IV, b, m)
    iw, q = _lane(zf, q, prm, P_IW, b, m)
    k_v, q = _lane(zf, q, prm, P_K0, b, m)
    k_w, q = _lane(zf, q, prm, P_K1, b, m)
    b00, q = _lane(zf, q, prm, P_B00, b, m)
    b01, q = _lane(zf, q, prm, P_B01, b, m)
    b10, q = _lane(zf, q, prm, P_B10, b, m)
    b11, q = _lane(zf, q, prm, P_B11, b, m)
    gain, q = _lane(zf, q, prm, P_GAIN, b, m)
    keep, q = _lane(zf, q, prm, P_KEEP, b, m)
    bound, q = _lane(zf, q, prm, P_BOUND, b, m)
    kv, q = _lane(zf, q, prm, P_KV, b, m)
    kvd, q = _lane(zf, q, prm, P_KVD, b, m)
    kw, q = _lane(zf, q, prm, P_KW, b, m)
    kwd, q = _lane(zf, q, prm, P_KWD, b, m)
    tau_pd, q = _lane(zf, q, prm, P_TAU_PD, b, m)
    # formed from them, as the single modules form them;
    # reciprocals of the divisors constant over the run (see the module doc)
    inv_track, q = _row(zf, q)
    inv_cpr, q = _row(zf, q)
    turn_r, q = _row(zf, q)
    turn_l, q = _row(zf, q)
    k_enc, q = _row(zf, q)
    den_xd, q = _row(zf, q)
    den_pd, q = _row(zf, q)
    id_a, q = _row(zf, q)
    id_inv, q = _row(zf, q)
    rho_gv, q = _row(zf, q)
    rho_gw, q = _row(zf, q)
    any_noisy = any_ident = any_grad = False
    for ln in range(LANES):
        inv_track[ln] = 1.0 / track[ln]
        inv_cpr[ln] = 1.0 / cpr[ln] if cpr[ln] > 0.0 else 0.0
        turn_r[ln], turn_l[ln] = sign_r[ln] * (1.0 / TWO_PI), sign_l[ln] * (1.0 / TWO_PI)
        k_enc[ln] = min(1.0, dt / enc_tau[ln]) if enc_tau[ln] > 0.0 else 0.0
        den_xd[ln] = tau_xd[ln] + dt if dt > 0.0 else 0.0
        den_pd[ln] = tau_pd[ln] + dt if dt > 0.0 else 0.0
        id_tau = prm[b + ln if ln < m else b, P_ID_TAU]
        id_a[ln] = dt / (id_tau + dt)  # as GainIdentifier.step forms them
        id_inv[ln] = 1.0 / (id_tau + dt)
        rho_gv[ln] = prm[b + ln if ln < m else b, P_RHO_GV] * dt
        rho_gw[ln] = prm[b + ln if ln < m else b, P_RHO_GW] * dt
        any_noisy |= noisy[ln] != 0.0
        any_ident |= rho_law[ln] == RHO_IDENT
        any_grad |= rho_law[ln] == RHO_GRADIENT
    is_ident, qb = _row(zb, qb)
    for ln in range(LANES):
        is_ident[ln] = rho_law[ln] == RHO_IDENT
    # the state, every S_ column in its order, a lane array each (stored back at the end)
    s0 = q
    for col in range(S_COLS):
        _, q = _lane(zf, q, st, col, b, m)
    x, y, th = zf[s0 + S_X], zf[s0 + S_Y], zf[s0 + S_TH]
    v, w, pr = zf[s0 + S_V], zf[s0 + S_W], zf[s0 + S_PR]
    pl, pc, ps = zf[s0 + S_PL], zf[s0 + S_PCOS], zf[s0 + S_PSIN]
    ox, oy, oth = zf[s0 + S_OX], zf[s0 + S_OY], zf[s0 + S_OTH]
    c_th, s_th, ov = zf[s0 + S_COS], zf[s0 + S_SIN], zf[s0 + S_OV]
    ow, prev_r, prev_l = zf[s0 + S_OW], zf[s0 + S_PREV_R], zf[s0 + S_PREV_L]
    vf_r, vf_l, vd_prev = zf[s0 + S_VF_R], zf[s0 + S_VF_L], zf[s0 + S_VD_PREV]
    xd_pa, xd_pb, xd_da = zf[s0 + S_XD_PA], zf[s0 + S_XD_PB], zf[s0 + S_XD_DA]
    xd_db, pd_pa, pd_pb = zf[s0 + S_XD_DB], zf[s0 + S_PD_PA], zf[s0 + S_PD_PB]
    pd_da, pd_db, n2 = zf[s0 + S_PD_DA], zf[s0 + S_PD_DB], zf[s0 + S_N2]
    t_p, sq_sum, err_max = zf[s0 + S_T_PLANT], zf[s0 + S_SQ_SUM], zf[s0 + S_ERR_MAX]
    tau_max, app_r, app_l = zf[s0 + S_TAU_MAX], zf[s0 + S_APPLIED_R], zf[s0 + S_APPLIED_L]
    slot, qi = _lane(zi, qi, ist, I_SLOT, b, m)
    delay, qi = _lane(zi, qi, ist, I_DELAY, b, m)
    payloads, qi = _lane(zi, qi, ist, I_PAYLOADS, b, m)
    updates, qi = _lane(zi, qi, ist, I_UPDATES, b, m)
    pulse_0, qi = _lane(zi, qi, ist, I_PULSE_0, b, m)
    pulse_1, qi = _lane(zi, qi, ist, I_PULSE_1, b, m)
    coef_0, qi = _lane(zi, qi, ist, I_COEF_0, b, m)
    pay_end, qi = _lane(zi, qi, ist, I_PAY_1, b, m)
    next_pay, qi = _lane(zi, qi, ist, I_PAY_0, b, m)
    # the true dynamics' coefficients (after the payloads applied so far)
    r_t, q = _row(zf, q)
    big_r_t, q = _row(zf, q)
    inv_m, q = _row(zf, q)
    inv_j, q = _row(zf, q)
    fv, q = _row(zf, q)
    fw, q = _row(zf, q)
    md, q = _row(zf, q)
    d_com, q = _row(zf, q)
    inv_r_t, q = _row(zf, q)
    t_next_pay, q = _row(zf, q)
    any_delay = any_pulses = False
    for ln in range(LANES):
        c = coef_0[ln] + payloads[ln]
        r_t[ln], big_r_t[ln] = coefs[c, 0], coefs[c, 1]
        inv_m[ln], inv_j[ln], fv[ln], fw[ln] = coefs[c, 2], coefs[c, 3], coefs[c, 4], \
            coefs[c, 5]
        md[ln], d_com[ln] = coefs[c, 6], coefs[c, 7]
        inv_r_t[ln] = 1.0 / r_t[ln]
        next_pay[ln] += payloads[ln]
        t_next_pay[ln] = pay_at[next_pay[ln]] if next_pay[ln] < pay_end[ln] else math.inf
        any_delay |= delay[ln] > 0
        any_pulses |= pulse_1[ln] > pulse_0[ln]
    h = dt / substeps
    # the learnt input gain rho_hat and the identifier's per-period state (its filters and
    # block sums: GainIdentifier's fields)
    rho_v, q = _lane(zf, q, gst, G_RHO_V, b, m)
    rho_w, q = _lane(zf, q, gst, G_RHO_W, b, m)
    primed, qb = _row(zb, qb)
    for ln in range(LANES):
        primed[ln] = gst[b + ln if ln < m else b, G_PRIMED] != 0.0
    uv, q = _lane(zf, q, gst, G_UV, b, m)
    uw, q = _lane(zf, q, gst, G_UW, b, m)
    xv, q = _lane(zf, q, gst, G_XV, b, m)
    xw, q = _lane(zf, q, gst, G_XW, b, m)
    blk_h, q = _lane(zf, q, gst, G_H, b, m)
    blk_n, q = _lane(zf, q, gst, G_N, b, m)
    # psi at the last step (6), the filters (9) and the block sums (11): columns G_P ..
    # G_P + 25 (G_Q = G_P + 6, G_SUM = G_Q + 9), stored back at the end
    g0 = q
    for col in range(G_P, G_SUM + 11):
        _, q = _lane(zf, q, gst, col, b, m)
    ps0, ps1, ps2, ps3, ps4, ps5 = zf[g0], zf[g0 + 1], zf[g0 + 2], zf[g0 + 3], zf[g0 + 4], \
        zf[g0 + 5]
    f0, f1, f2, f3, f4 = zf[g0 + 6], zf[g0 + 7], zf[g0 + 8], zf[g0 + 9], zf[g0 + 10]
    f5, f6, f7, f8 = zf[g0 + 11], zf[g0 + 12], zf[g0 + 13], zf[g0 + 14]
    sm0, sm1, sm2, sm3 = zf[g0 + 15], zf[g0 + 16], zf[g0 + 17], zf[g0 + 18]
    sm4, sm5, sm6, sm7 = zf[g0 + 19], zf[g0 + 20], zf[g0 + 21], zf[g0 + 22]
    sm8, sm9, sm10 = zf[g0 + 23], zf[g0 + 24], zf[g0 + 25]
    sums = g0 + 15  # the row of sm0
    # the RBF network: centres and W, unit by unit
    n_units = centres.shape[1]
    net = np.empty((n_units, 4, LANES))  # per unit: centre (v, w), W (v, w)
    cen_v, cen_w, w_v, w_w = net[:, 0], net[:, 1], net[:, 2], net[:, 3]
    for u in range(n_units):
        for ln in range(LANES):
            i = b + ln if ln < m else b
            cen_v[u, ln], cen_w[u, ln] = centres[i, u, 0], centres[i, u, 1]
            w_v[u, ln], w_w[u, ln] = weights[i, u, 0], weights[i, u, 1]
    # the period's values, a lane array each
    pos_r, q = _row(zf, q)
    pos_l, q = _row(zf, q)
    vel_r, q = _row(zf, q)
    vel_l, q = _row(zf, q)
    rx, q = _row(zf, q)
    ry, q = _row(zf, q)
    vr, q = _row(zf, q)
    turn, q = _row(zf, q)
    heading, q = _row(zf, q)
    ch, q = _row(zf, q)
    sh, q = _row(zf, q)
    vd, q = _row(zf, q)
    wd, q = _row(zf, q)
    e_1, q = _row(zf, q)
    ev, q = _row(zf, q)
    ew, q = _row(zf, q)
    tr, q = _row(zf, q)
    tl, q = _row(zf, q)
    fl, q = _row(zf, q)
    ft, q = _row(zf, q)
    u_v, q = _row(zf, q)
    u_w, q = _row(zf, q)
    dfl, q = _row(zf, q)
    y0, q = _row(zf, q)
    y1, q = _row(zf, q)
    acc0, q = _row(zf, q)
    acc1, q = _row(zf, q)
    m2, q = _row(zf, q)
    z, q = _row(zf, q)
    p_u, q = _row(zf, q)
    tv, q = _row(zf, q)
    tw, q = _row(zf, q)
    work = np.empty(LANES, dtype=np.int64)  # exp_lanes's and tanh_lanes's
    adapt, qb = _row(zb, qb)
    restart, qb = _row(zb, qb)
    block_end, qb = _row(zb, qb)
    # copies to run a stage again with libm's cos and sin (a large heading increment)
    keep9 = zf[q:q + 9]
    q += 9
    if q > LANE_ROWS or qi > LANE_INT_ROWS or qb > LANE_FLAG_ROWS:
        raise ValueError("the lane buffers are too small: raise LANE_ROWS and the others")
    nl = -(-m // 4) * 4  # the lanes computed: m rounded up to whole AVX2 registers
    for j in range(n_k):
        k = k0 + j
        t = k * dt
        # read encoders: true wheel angles and speeds -> turns, filtered turns/s (+ noise)
        for ln in range(nl):
            om_r = (v[ln] + big_r_t[ln] * w[ln]) * inv_r_t[ln]
            om_l = (v[ln] - big_r_t[ln] * w[ln]) * inv_r_t[ln]
            pos_r[ln], vf_r[ln] = _encoder(pr[ln], om_r, sign_r[ln], cpr[ln], inv_cpr[ln],
                                           turn_r[ln], k_enc[ln], vf_r[ln], k == 0)
            pos_l[ln], vf_l[ln] = _encoder(pl[ln], om_l, sign_l[ln], cpr[ln], inv_cpr[ln],
                                           turn_l[ln], k_enc[ln], vf_l[ln], k == 0)
            vel_r[ln], vel_l[ln] = vf_r[ln], vf_l[ln]
        if any_noisy:
            for ln in range(m):
                if noisy[ln] != 0.0:
                    vel_r[ln] += noise[j, b + ln, 0]
                    vel_l[ln] += noise[j, b + ln, 1]
        # odometry (the series rotations; libm's for all lanes if one increment is large)
        for ln in range(nl):
            keep9[0, ln], keep9[1, ln], keep9[2, ln] = ox[ln], oy[ln], oth[ln]
            keep9[3, ln], keep9[4, ln] = c_th[ln], s_th[ln]
        large = 0
        for ln in range(nl):
            ox[ln], oy[ln], oth[ln], c_th[ln], s_th[ln], ov[ln], ow[ln], ok = _odometry(
                pos_r[ln], pos_l[ln], vel_r[ln], vel_l[ln], prev_r[ln], prev_l[ln], ox[ln],
                oy[ln], oth[ln], c_th[ln], s_th[ln], r_n[ln], inv_track[ln], k > 0, True)
            large += 0 if ok else 1
        if large:
            for ln in range(nl):
                ox[ln], oy[ln], oth[ln], c_th[ln], s_th[ln], ov[ln], ow[ln], ok = _odometry(
                    pos_r[ln], pos_l[ln], vel_r[ln], vel_l[ln], prev_r[ln], prev_l[ln],
                    keep9[0, ln], keep9[1, ln], keep9[2, ln], keep9[3, ln], keep9[4, ln],
                    r_n[ln], inv_track[ln], k > 0, False)
        for ln in range(nl):
            prev_r[ln], prev_l[ln] = pos_r[ln], pos_l[ln]
        # the reference at t
        if shared_ref:
            for ln in range(nl):
                rx[ln], ry[ln], vr[ln], turn[ln] = ref[j, F_X], ref[j, F_Y], ref[j, F_VR], \
                    ref[j, F_TURN]
                heading[ln], ch[ln], sh[ln] = ref[j, F_HEADING], ref[j, F_COS_H], \
                    ref[j, F_SIN_H]
        else:
            for ln in range(nl):
                i = b + ln if ln < m else b
                rx[ln], ry[ln], rdx, rdy, rddx, rddy = _reference(
                    ref_kind, prm[i, P_CX], prm[i, P_CY], prm[i, P_AMP], prm[i, P_OMEGA],
                    prm[i, P_SPEED], t)
                vr[ln], turn[ln], heading[ln], ch[ln], sh[ln] = _feedforward(rdx, rdy, rddx,
                                                                             rddy)
        if k % REANCHOR == 0:  # fresh cos, sin of the odometry's heading now and then
            for ln in range(nl):
                c_th[ln], s_th[ln] = math.cos(oth[ln]), math.sin(oth[ln])
        # kinematic law, limits, X_d'
        for ln in range(nl):
            vd_, wd_, e_1[ln] = _kanayama(ox[ln], oy[ln], c_th[ln], s_th[ln], rx[ln], ry[ln],
                                          vr[ln], turn[ln], ch[ln], sh[ln], kx[ln], ky[ln],
                                          kth[ln])
            vd_, wd_ = limit_speeds(vd_, wd_, vd_prev[ln], r_n[ln], big_r_n[ln],
                                    wheel_max[ln], accel[ln], dt)
            vd_prev[ln] = vd_
            xd_da[ln], xd_db[ln] = _derivative(vd_, wd_, xd_pa[ln], xd_pb[ln], xd_da[ln],
                                               xd_db[ln], tau_xd[ln], den_xd[ln], k > 0)
            xd_pa[ln], xd_pb[ln] = vd_, wd_
            vd[ln], wd[ln] = vd_, wd_
            ev[ln], ew[ln] = vd_ - ov[ln], wd_ - ow[ln]
        # torque law
        if law == LAW_RBF:
            for ln in range(nl):
                adapt[ln] = math.isfinite(ov[ln] + ow[ln])
            if any_ident:  # the identifier takes X first, inside its gate
                for ln in range(nl):
                    z[ln] = ov[ln] / COULOMB_V_M_S
                    p_u[ln] = ow[ln] / COULOMB_W_RAD_S
                tanh_lanes(z, tv, nl, work)
                tanh_lanes(p_u, tw, nl, work)
                n_restart = n_end = 0
                for ln in range(nl):
                    # GainIdentifier.step: restart (out of the gate before) or advance the
                    # filters and block sums, both formed and one selected per lane
                    gate = (is_ident[ln] & adapt[ln] & (abs(ev[ln]) < gate_v[ln])
                            & (abs(ew[ln]) < gate_w[ln]))
                    adv = gate & primed[ln]
                    rst = gate & (not primed[ln])
                    o_v, o_w, t_v, t_w = ov[ln], ow[ln], tv[ln], tw[ln]
                    w2, vw = o_w * o_w, o_v * o_w
                    a = id_a[ln]
                    yv = (o_v - xv[ln]) * id_inv[ln]
                    yw = (o_w - xw[ln]) * id_inv[ln]
                    n_xv = xv[ln] + a * (o_v - xv[ln])
                    n_xw = xw[ln] + a * (o_w - xw[ln])
                    # F[psi], psi = (v, w^2, tanh_v, w, v w, tanh_w) by the trapezoid
                    n0 = f0[ln] + a * (0.5 * (ps0[ln] + o_v) - f0[ln])
                    n1 = f1[ln] + a * (0.5 * (ps1[ln] + w2) - f1[ln])
                    n2_ = f2[ln] + a * (0.5 * (ps2[ln] + t_v) - f2[ln])
                    n3 = f3[ln] + a * (0.5 * (ps3[ln] + o_w) - f3[ln])
                    n4 = f4[ln] + a * (0.5 * (ps4[ln] + vw) - f4[ln])
                    n5 = f5[ln] + a * (0.5 * (ps5[ln] + t_w) - f5[ln])
                    n6 = f6[ln] + a * (1.0 - f6[ln])
                    n7 = f7[ln] + a * (uv[ln] - f7[ln])
                    n8 = f8[ln] + a * (uw[ln] - f8[ln])
                    f0[ln] = n0 if adv else (0.0 if rst else f0[ln])
                    f1[ln] = n1 if adv else (0.0 if rst else f1[ln])
                    f2[ln] = n2_ if adv else (0.0 if rst else f2[ln])
                    f3[ln] = n3 if adv else (0.0 if rst else f3[ln])
                    f4[ln] = n4 if adv else (0.0 if rst else f4[ln])
                    f5[ln] = n5 if adv else (0.0 if rst else f5[ln])
                    f6[ln] = n6 if adv else (0.0 if rst else f6[ln])
                    f7[ln] = n7 if adv else (0.0 if rst else f7[ln])
                    f8[ln] = n8 if adv else (0.0 if rst else f8[ln])
                    sm0[ln] = sm0[ln] + n0 if adv else (0.0 if rst else sm0[ln])
                    sm1[ln] = sm1[ln] + n1 if adv else (0.0 if rst else sm1[ln])
                    sm2[ln] = sm2[ln] + n2_ if adv else (0.0 if rst else sm2[ln])
                    sm3[ln] = sm3[ln] + n3 if adv else (0.0 if rst else sm3[ln])
                    sm4[ln] = sm4[ln] + n4 if adv else (0.0 if rst else sm4[ln])
                    sm5[ln] = sm5[ln] + n5 if adv else (0.0 if rst else sm5[ln])
                    sm6[ln] = sm6[ln] + n6 if adv else (0.0 if rst else sm6[ln])
                    sm7[ln] = sm7[ln] + n7 if adv else (0.0 if rst else sm7[ln])
                    sm8[ln] = sm8[ln] + n8 if adv else (0.0 if rst else sm8[ln])
                    sm9[ln] = sm9[ln] + yv if adv else (0.0 if rst else sm9[ln])
                    sm10[ln] = sm10[ln] + yw if adv else (0.0 if rst else sm10[ln])
                    xv[ln] = n_xv if adv else (o_v if rst else xv[ln])
                    xw[ln] = n_xw if adv else (o_w if rst else xw[ln])
                    ps0[ln] = o_v if gate else ps0[ln]
                    ps1[ln] = w2 if gate else ps1[ln]
                    ps2[ln] = t_v if gate else ps2[ln]
                    ps3[ln] = o_w if gate else ps3[ln]
                    ps4[ln] = vw if gate else ps4[ln]
                    ps5[ln] = t_w if gate else ps5[ln]
                    bn = blk_n[ln] + 1.0 if adv else (0.0 if rst else blk_n[ln])
                    bh = blk_h[ln] + dt if adv else (0.0 if rst else blk_h[ln])
                    blk_n[ln], blk_h[ln] = bn, bh
                    primed[ln] = gate if is_ident[ln] else primed[ln]
                    end = adv & (bh >= SOLVE_PERIOD_S)
                    restart[ln], block_end[ln] = rst, end
                    n_restart += 1 if rst else 0
                    n_end += 1 if end else 0
                if n_restart:  # a restart drops the pending block
                    for ln in range(m):
                        if restart[ln]:
                            gst[b + ln, G_PEND_N] = 0.0
                if n_end:  # the block's end: its least squares (_ident_solve) on the row
                    for ln in range(m):
                        if block_end[ln]:
                            g = gst[b + ln]
                            for col in range(11):
                                g[G_SUM + col] = zf[sums + col, ln]
                            g[G_H], g[G_N] = blk_h[ln], blk_n[ln]
                            _ident_solve(g, prm[b + ln, P_ID_FORGET], prm[b + ln, P_ID_MIN_V],
                                         prm[b + ln, P_ID_MIN_W], rho_lo[ln], rho_hi[ln])
                            for col in range(11):
                                zf[sums + col, ln] = 0.0
                            blk_h[ln] = blk_n[ln] = 0.0
                            rho_v[ln], rho_w[ln] = g[G_RHO_V], g[G_RHO_W]
            # RBF law, eq. (12), (22): the units one by one, the lanes in each
            for ln in range(nl):
                acc0[ln] = acc1[ln] = m2[ln] = 0.0
            for u in range(n_units):
                for ln in range(nl):
                    zv = (ov[ln] - cen_v[u, ln]) * iv[ln]
                    zw = (ow[ln] - cen_w[u, ln]) * iw[ln]
                    z[ln] = (zv * zv + zw * zw) * -0.5
                exp_lanes(z, p_u, nl, work)
                for ln in range(nl):
                    p = p_u[ln]
                    w0, w1 = w_v[u, ln], w_w[u, ln]
                    acc0[ln] += p * w0
                    acc1[ln] += p * w1
                    kp = keep[ln]
                    ge_v, ge_w = p * ev[ln] * gain[ln], p * ew[ln] * gain[ln]
                    u0 = w0 * kp + ge_v if kp != 1.0 else w0 + ge_v
                    u1 = w1 * kp + ge_w if kp != 1.0 else w1 + ge_w
                    w0 = u0 if adapt[ln] else w0
                    w1 = u1 if adapt[ln] else w1
                    w_v[u, ln], w_w[u, ln] = w0, w1
                    m2[ln] += w0 * w0 + w1 * w1
            n_proj = 0
            for ln in range(nl):
                n2[ln] = m2[ln] if adapt[ln] else n2[ln]
                proj = adapt[ln] & (bound[ln] > 0.0) & (math.sqrt(n2[ln]) > bound[ln])
                n_proj += 1 if proj else 0
            if n_proj:  # the projection onto |W|_F <= bound (RbfTorqueController._project)
                for ln in range(m):
                    if adapt[ln] and bound[ln] > 0.0 and math.sqrt(n2[ln]) > bound[ln]:
                        kq = bound[ln] / math.sqrt(n2[ln])
                        s2 = 0.0
                        for u in range(n_units):
                            w0 = w_v[u, ln] = w_v[u, ln] * kq
                            w1 = w_w[u, ln] = w_w[u, ln] * kq
                            s2 += w0 * w0 + w1 * w1
                        n2[ln] = s2
            for ln in range(nl):
                y0[ln] = xd_da[ln] - acc0[ln]
                y1[ln] = xd_db[ln] - acc1[ln]
                a0 = rho_v[ln] * y0[ln] + k_v[ln] * ev[ln]
                a1 = rho_w[ln] * y1[ln] + k_w[ln] * ew[ln]
                tr[ln] = b00[ln] * a0 + b01[ln] * a1
                tl[ln] = b10[ln] * a0 + b11[ln] * a1
                updates[ln] += 1 if adapt[ln] else 0
            if any_ident:  # the torque acts over the next period
                for ln in range(nl):
                    a_v, a_w = _ident_applied(tr[ln], tl[ln], id_lim[ln], id_bv[ln],
                                              id_bw[ln])
                    uv[ln] = a_v if is_ident[ln] else uv[ln]
                    uw[ln] = a_w if is_ident[ln] else uw[ln]
            if any_grad:  # rho_hat' = Gamma e y, in the gate
                for ln in range(nl):
                    on = ((rho_law[ln] == RHO_GRADIENT) & adapt[ln]
                          & (abs(ev[ln]) < rho_gate_v[ln]) & (abs(ew[ln]) < rho_gate_w[ln]))
                    rv = rho_v[ln] + rho_gv[ln] * ev[ln] * y0[ln]
                    rw = rho_w[ln] + rho_gw[ln] * ew[ln] * y1[ln]
                    lo, hi = rho_lo[ln], rho_hi[ln]
                    rv = lo if rv < lo else (hi if rv > hi else rv)
                    rw = lo if rw < lo else (hi if rw > hi else rw)
                    rho_v[ln] = rv if on else rho_v[ln]
                    rho_w[ln] = rw if on else rho_w[ln]
        else:
            for ln in range(nl):
                pd_da[ln], pd_db[ln] = _derivative(ev[ln], ew[ln], pd_pa[ln], pd_pb[ln],
                                                   pd_da[ln], pd_db[ln], tau_pd[ln],
                                                   den_pd[ln], k > 0)
                pd_pa[ln], pd_pb[ln] = ev[ln], ew[ln]
                tr[ln], tl[ln] = pd_torques(ev[ln], ew[ln], pd_da[ln], pd_db[ln], kv[ln],
                                            kvd[ln], kw[ln], kwd[ln], law == LAW_PD_LITERAL)
        # guard; the streamed figures (as run_batch: squared position error, |torque|)
        after = t >= settle
        for ln in range(nl):
            tr[ln], tl[ln] = _guard(tr[ln], tl[ln], tau_lim[ln])
            ex, ey = rx[ln] - ox[ln], ry[ln] - oy[ln]
            e2 = ex * ex + ey * ey
            em = err_max[ln]
            err_max[ln] = e2 if (not math.isnan(em)) & (math.isnan(e2) | (e2 > em)) else em
            sq_sum[ln] = sq_sum[ln] + e2 if after else sq_sum[ln]
            a_tr, a_tl = abs(tr[ln]), abs(tl[ln])
            peak = a_tr if a_tr > a_tl else a_tl
            tau_max[ln] = peak if peak > tau_max[ln] else tau_max[ln]
        if record:
            for ln in range(m):
                _record(rec, j, b + ln, (t, ox[ln], oy[ln], oth[ln], rx[ln], ry[ln],
                                         rx[ln] - ox[ln], ry[ln] - oy[ln], ov[ln], ow[ln],
                                         vd[ln], wd[ln], tr[ln], tl[ln], e_1[ln],
                                         _wrap(heading[ln] - oth[ln]), math.sqrt(n2[ln]),
                                         x[ln], y[ln], th[ln]))
        # plant step: payloads due, delay line, motor limits, pulses, RK4
        due = 0
        for ln in range(nl):
            due += 1 if t_next_pay[ln] <= t_p[ln] + 1e-12 else 0
        if due:
            for ln in range(m):
                while t_next_pay[ln] <= t_p[ln] + 1e-12:
                    payloads[ln] += 1
                    next_pay[ln] += 1
                    c = coef_0[ln] + payloads[ln]
                    inv_m[ln], inv_j[ln], fv[ln], fw[ln] = coefs[c, 2], coefs[c, 3], \
                        coefs[c, 4], coefs[c, 5]
                    md[ln], d_com[ln] = coefs[c, 6], coefs[c, 7]
                    t_next_pay[ln] = (pay_at[next_pay[ln]] if next_pay[ln] < pay_end[ln]
                                      else math.inf)
        if any_delay:
            for ln in range(m):
                tr[ln], tl[ln], slot[ln] = _delay(tr[ln], tl[ln], ring, b + ln, slot[ln],
                                                  delay[ln])
        for ln in range(nl):
            tr[ln], tl[ln] = _clip(tr[ln], plant_lim[ln]), _clip(tl[ln], plant_lim[ln])
            app_r[ln], app_l[ln] = tr[ln], tl[ln]
            fl[ln] = ft[ln] = 0.0
        if any_pulses:
            for ln in range(m):
                if pulse_1[ln] > pulse_0[ln]:
                    xr, xl, fl[ln], ft[ln] = _pulses(t_p[ln], pulse_0[ln], pulse_1[ln],
                                                     pulses)
                    tr[ln], tl[ln] = tr[ln] + xr, tl[ln] + xl
        if k % REANCHOR == 0:  # fresh cos, sin of the plant's heading now and then
            for ln in range(nl):
                pc[ln], ps[ln] = math.cos(th[ln]), math.sin(th[ln])
        for ln in range(nl):
            keep9[0, ln], keep9[1, ln], keep9[2, ln] = x[ln], y[ln], th[ln]
            keep9[3, ln], keep9[4, ln], keep9[5, ln] = pc[ln], ps[ln], v[ln]
            keep9[6, ln], keep9[7, ln], keep9[8, ln] = w[ln], pr[ln], pl[ln]
        large = 0
        for ln in range(nl):
            u_v[ln], u_w[ln], dfl[ln] = _rk4_inputs(tr[ln], tl[ln], ft[ln], inv_r_t[ln],
                                                    big_r_t[ln], d_com[ln])
        for _ in range(substeps):
            for ln in range(nl):
                (x[ln], y[ln], th[ln], pc[ln], ps[ln], v[ln], w[ln], pr[ln], pl[ln],
                 ok) = _rk4_step(x[ln], y[ln], th[ln], pc[ln], ps[ln], v[ln], w[ln], pr[ln],
                                 pl[ln], h, u_v[ln], u_w[ln], fl[ln], dfl[ln], inv_r_t[ln],
                                 big_r_t[ln], inv_m[ln], inv_j[ln], fv[ln], fw[ln], md[ln],
                                 True)
                large += 0 if ok else 1
        if large:  # again with libm's cos and sin where an increment is large
            for ln in range(nl):
                (x[ln], y[ln], th[ln], pc[ln], ps[ln], v[ln], w[ln], pr[ln],
                 pl[ln]) = _rk4(keep9[0, ln], keep9[1, ln], keep9[2, ln], keep9[3, ln],
                                keep9[4, ln], keep9[5, ln], keep9[6, ln], keep9[7, ln],
                                keep9[8, ln], h, substeps, tr[ln], tl[ln], fl[ln], ft[ln],
                                inv_r_t[ln], big_r_t[ln], inv_m[ln], inv_j[ln], fv[ln],
                                fw[ln], md[ln], d_com[ln])
        for ln in range(nl):
            t_p[ln] += dt
    # the state back into the robots' rows
    for col in range(S_COLS):
        _store(st, col, b, m, zf[s0 + col])
    _store(ist, I_SLOT, b, m, slot)
    _store(ist, I_PAYLOADS, b, m, payloads)
    _store(ist, I_UPDATES, b, m, updates)
    _store(gst, G_RHO_V, b, m, rho_v)
    _store(gst, G_RHO_W, b, m, rho_w)
    for ln in range(m):
        gst[b + ln, G_PRIMED] = 1.0 if primed[ln] else 0.0
    _store(gst, G_UV, b, m, uv)
    _store(gst, G_UW, b, m, uw)
    _store(gst, G_XV, b, m, xv)
    _store(gst, G_XW, b, m, xw)
    _store(gst, G_H, b, m, blk_h)
    _store(gst, G_N, b, m, blk_n)
    for col in range(G_P, G_SUM + 11):
        _store(gst, col, b, m, zf[g0 + col - G_P])
    for u in range(n_units):
        for ln in range(m):
            weights[b + ln, u, 0], weights[b + ln, u, 1] = w_v[u, ln], w_w[u, ln]


@_jit(parallel=True)
def _advance_parallel(k0: int, n_k: int, dt: float, settle: float, law: int,
                      ref_kind: int, shared_ref: bool, record: bool, substeps: int,
                      prm: np.ndarray, ist: np.ndarray, st: np.ndarray, gst: np.ndarray,
                      centres: np.ndarray, weights: np.ndarray, ring: np.ndarray,
                      pulses: np.ndarray, coefs: np.ndarray, pay_at: np.ndarray,
                      noise: np.ndarray, ref: np.ndarray, rec: np.ndarray) -> None:
    """Every robot through steps k0 .. k0 + n_k - 1, LANES robots at a time, the groups
    over the threads (the robots are independent)."""
    n = prm.shape[0]
    for q in _prange((n + LANES - 1) // LANES):
        b = q * LANES
        _group(b, min(LANES, n - b), k0, n_k, dt, settle, law, ref_kind, shared_ref, record,
               substeps, prm, ist, st, gst, centres, weights, ring, pulses, coefs, pay_at,
               noise, ref, rec)


@_jit()
def _advance_serial(k0: int, n_k: int, dt: float, settle: float, law: int,
                    ref_kind: int, shared_ref: bool, record: bool, substeps: int,
                    prm: np.ndarray, ist: np.ndarray, st: np.ndarray, gst: np.ndarray,
                    centres: np.ndarray, weights: np.ndarray, ring: np.ndarray,
                    pulses: np.ndarray, coefs: np.ndarray, pay_at: np.ndarray,
                    noise: np.ndarray, ref: np.ndarray, rec: np.ndarray) -> None:
    """:func:`_advance_parallel` on one thread: for few robots, or a process per core. A
    function of its own: numba's cache tells functions apart by name and signature, not
    by their options."""
    n = prm.shape[0]
    for q in range((n + LANES - 1) // LANES):
        b = q * LANES
        _group(b, min(LANES, n - b), k0, n_k, dt, settle, law, ref_kind, shared_ref, record,
               substeps, prm, ist, st, gst, centres, weights, ring, pulses, coefs, pay_at,
               noise, ref, rec)


# ------------------------------------------------------------------------------------------
# The driver: pack the scenarios, call the kernel block by block
# ------------------------------------------------------------------------------------------
@dataclass
class KernelRun:
    """What :func:`run_kernel` gives back; arrays over the N robots."""

    #: (steps, N, 20) record (the runner's columns), or None.
    rec: np.ndarray | None
    #: Sum of squared position errors (m^2) at t >= settle_s, max squared error (m^2),
    #: peak |torque| (Nm).
    sq_sum: np.ndarray
    err_max: np.ndarray
    tau_max: np.ndarray
    #: (N, n_units, 2) final W; |W|_F as the law keeps it; adaptation steps.
    weights: np.ndarray
    weight_norm: np.ndarray
    update_count: np.ndarray
    #: (7, N) plant state (x, y, theta, v, w, phi_R, phi_L); plant time, s; payload
    #: changes applied per robot and each robot's true parameters after them; the last
    #: torques the motors applied (2, N), Nm.
    plant_state: np.ndarray
    plant_t_s: float
    payloads_applied: np.ndarray
    true_params: list[Any]
    applied_torque_nm: np.ndarray
    #: (5, N) odometry: x, y, theta, v, w.
    odometry: np.ndarray
    #: (N, 2) rho_hat = (rho_v, rho_w), the learnt input gain (ones where it is off).
    gain_estimate: np.ndarray
    #: Wall time of the steps (s), of the first call (compile or cache load, s), threads.
    wall_s: float
    compile_s: float
    threads: int


def _law_code(c: Any) -> int:
    if c.torque == "rbf":
        return LAW_RBF
    return LAW_PD_LITERAL if c.pd.form == "literal" else LAW_PD_STABLE


def _pack_robot(i: int, s: SimScenario, plant: Plant, dt: float, prm: np.ndarray,
                st: np.ndarray) -> None:
    """Robot i's constants into ``prm[i]`` and its start into ``st[i]``, each number
    formed as the single modules form it (so the kernel starts from the same floats)."""
    c, nom, ref = s.controller, s.nominal, s.scenario.reference
    p = prm[i]
    p[P_R], p[P_TRACK], p[P_BIG_R] = nom.wheel_radius_m, nom.track_width_m, nom.half_track_m
    p[P_KX], p[P_KY], p[P_KTH] = c.kanayama.kx, c.kanayama.ky, c.kanayama.kth
    p[P_WHEEL_LIM], p[P_ACCEL] = c.limits.wheel_speed_rad_s, c.limits.accel_m_s2
    p[P_TAU_XD], p[P_TAU_LIM] = c.xd_dot_tau_s, c.limits.torque_nm or nom.torque_limit_nm
    if c.torque == "rbf":
        rbf = c.rbf
        inv_w = 1.0 / np.array(rbf.widths, dtype=float)
        bi = np.linalg.inv(np.array(nom.bu, dtype=float))
        p[P_IV], p[P_IW] = float(inv_w[0]), float(inv_w[1])
        p[P_K0], p[P_K1] = float(rbf.gain_k[0]), float(rbf.gain_k[1])
        p[P_B00], p[P_B01], p[P_B10], p[P_B11] = (float(b) for b in bi.ravel())
        sign = 1.0 if rbf.paper_sign else -1.0
        p[P_GAIN] = sign * float(rbf.learning_rate) * dt  # -F dt
        decay = float(rbf.learning_rate * rbf.sigma)
        p[P_KEEP] = 1.0 - decay * dt if decay > 0.0 else 1.0
        p[P_BOUND] = float(rbf.weight_bound)
        _pack_gain(rbf, nom, p)
    else:
        pd = c.pd
        p[P_KV], p[P_KVD], p[P_KW], p[P_KWD] = pd.kv, pd.kvd, pd.kw, pd.kwd
        p[P_TAU_PD] = pd.deriv_tau_s
    p[P_CX], p[P_CY] = ref.centre
    p[P_AMP], p[P_OMEGA], p[P_SPEED] = ref.amplitude_m, 2.0 * math.pi / ref.period_s, \
        ref.speed_m_s
    enc = plant.encoders
    spec = enc[0].spec
    p[P_PLANT_LIM] = plant.params.torque_limit_nm
    p[P_SIGN_R], p[P_SIGN_L] = enc[0].sign, enc[1].sign
    p[P_CPR], p[P_ENC_TAU] = spec.counts_per_rev, spec.vel_filter_tau_s
    p[P_NOISY] = 1.0 if spec.vel_noise_turns_s > 0.0 else 0.0
    q = st[i]
    q[S_X:S_PL + 1] = plant.state
    q[S_OX], q[S_OY], q[S_OTH] = s.scenario.start.pose_rad
    q[S_COS], q[S_SIN] = math.cos(q[S_OTH]), math.sin(q[S_OTH])
    q[S_PCOS], q[S_PSIN] = math.cos(q[S_TH]), math.sin(q[S_TH])


def _pack_gain(rbf: RbfConfig, nom: Any, p: np.ndarray) -> None:
    """The learnt input gain's settings of one robot into its row ``p``, each number as
    RbfTorqueController and GainIdentifier form it."""
    if rbf.gain_adapt:
        p[P_RHO_LAW] = RHO_IDENT if rbf.gain_law == "identifier" else RHO_GRADIENT
    p[P_RHO_GV], p[P_RHO_GW] = float(rbf.gain_rate_v), float(rbf.gain_rate_w)
    p[P_RHO_LO], p[P_RHO_HI] = float(rbf.gain_min), float(rbf.gain_max)
    p[P_RHO_GATE_V] = float(rbf.gain_gate_v_m_s) or math.inf
    p[P_RHO_GATE_W] = float(rbf.gain_gate_w_rad_s) or math.inf
    forget = float(rbf.gain_id_forget_s)
    p[P_ID_TAU], p[P_ID_FORGET] = float(rbf.gain_id_tau_s), forget
    p[P_ID_MIN_V] = float(rbf.gain_id_excitation_v_m_s2) ** 2 * forget
    p[P_ID_MIN_W] = float(rbf.gain_id_excitation_w_rad_s2) ** 2 * forget
    bu = np.array(nom.bu, dtype=float)
    p[P_ID_BV], p[P_ID_BW] = float(bu[0, 0]), float(bu[1, 0])
    p[P_ID_LIM] = float(nom.torque_limit_nm)
    p[P_ID_GATE_V] = float(rbf.gain_id_gate_v_m_s) or math.inf
    p[P_ID_GATE_W] = float(rbf.gain_id_gate_w_rad_s) or math.inf


def _ident_start(n: int) -> np.ndarray:
    """The identifier state of n robots as GainIdentifier.reset leaves it: rho_hat = 1,
    R = RIDGE I, theta_hat = theta0 = (0, 0, 0, 0, 1), I_beta = RIDGE, no data."""
    gst = np.zeros((n, G_COLS))
    gst[:, G_RHO_V] = gst[:, G_RHO_W] = 1.0
    for r0 in (G_R_V, G_R_W):
        for k in range(5):
            gst[:, r0 + k * (k + 1) // 2 + k] = RIDGE
    gst[:, G_TH_V + 4] = gst[:, G_TH_W + 4] = 1.0
    gst[:, G_INFO_V] = gst[:, G_INFO_W] = RIDGE
    return gst


def _plant_tables(plants: Sequence[Plant], ist: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[list[Any]]]:
    """Pulses, dynamics coefficients (before and after each payload change), payload
    times and delay rings of every robot, their index ranges into ``ist``; and each
    robot's true parameters after each change."""
    pulses: list[tuple[float, ...]] = []
    coefs: list[tuple[float, ...]] = []
    pay_at: list[float] = []
    params: list[list[Any]] = []
    for i, pl in enumerate(plants):
        q = ist[i]
        q[I_DELAY] = pl.options.delay_steps
        q[I_PULSE_0] = len(pulses)
        pulses += pl._pulses  # (t0, t1, F_long, F_lat, tau_R, tau_L), the plant's order
        q[I_PULSE_1] = len(pulses)
        q[I_COEF_0] = len(coefs)
        q[I_PAY_0] = len(pay_at)
        par = [pl.params]
        coefs.append(pl.dynamics.coefficients())
        for e in pl._payloads:  # sorted by time, as the plant applies them
            par.append(par[-1].with_payload(e.mass_kg, e.inertia_kgm2))
            coefs.append(Dynamics(par[-1], pl.options.offset_terms).coefficients())
            pay_at.append(e.at_s)
        q[I_PAY_1] = len(pay_at)
        params.append(par)
    d_max = max(1, int(ist[:, I_DELAY].max()))
    ring = np.zeros((len(plants), d_max, 2))
    return (np.array(pulses, dtype=float).reshape(-1, 6), np.array(coefs, dtype=float),
            np.array(pay_at + [math.inf], dtype=float), ring, params)


def _kernel(n: int, parallel: bool | None) -> tuple[Callable[..., None], int]:
    """The parallel kernel and its threads when there is a group of LANES robots for every
    thread (or ``parallel``), else the serial one."""
    threads = max(1, min(-(-n // LANES), numba.get_num_threads()))
    if parallel is None:
        parallel = threads > 1
    return (_advance_parallel, max(1, threads)) if parallel else (_advance_serial, 1)


def compile_kernel(parallel: bool = True) -> float:
    """Compile (or load from the cache) one kernel; returns the seconds it took."""
    if numba is None:
        raise NumbaMissing()
    f = _advance_parallel if parallel else _advance_serial
    t0 = time.perf_counter()
    _call_empty(f)
    return time.perf_counter() - t0


def _marker(f: Callable[..., None]) -> Path | None:
    """The file that says ``f`` is in numba's cache (in the folder versioned by the
    kernels' sources, :mod:`firmware_py.core.jit`), or None when nothing is cached."""
    if numba is None or not jit.CACHE:
        return None
    from numba.core import config
    return Path(config.CACHE_DIR) / f"rbfbot-{f.__name__}.compiled"


def compile_notice(n_robots: int) -> str | None:
    """A line for the user when the kernel that ``n_robots`` robots run on is not in the
    cache yet (its first run compiles it: 1-2 min on this 2-core machine), else None."""
    if numba is None:
        return None
    mark = _marker(_kernel(n_robots, None)[0])
    if mark is None or mark.exists():
        return None
    return ("compiling the batch kernel: 1-2 min on its first run after an install or an "
            "update, then loaded from the cache")


def warm(n_robots: int) -> float:
    """Compile (or load) the kernel that ``n_robots`` robots run on; returns the seconds
    it took (for a parent process, so that its workers load it from the cache instead
    of each compiling it)."""
    return compile_kernel(parallel=_kernel(n_robots, None)[0] is _advance_parallel)


def _call_empty(f: Callable[..., None]) -> None:
    """A call with no robot and no step: compiles for the kernel's one signature."""
    z2 = np.zeros((0, 1))
    z3 = np.zeros((1, 1, 2))
    mark = _marker(f)
    f(0, 0, 1e-3, 0.0, 0, 0, False, False, 1, np.zeros((0, P_COLS)),
      np.zeros((0, I_COLS), dtype=np.int64), np.zeros((0, S_COLS)), np.zeros((0, G_COLS)),
      z3, z3, z3,
      np.zeros((0, 6)), np.zeros((1, 8)), np.zeros(1), z3, z2, np.zeros((1, 1, N_COLUMNS)))
    if mark is not None and not mark.exists():
        try:
            mark.touch()
        except OSError:  # a cache folder gone or read-only: only the notice is wrong
            pass


def run_kernel(scs: Sequence[SimScenario], plants: Sequence[Plant], record: bool = False,
               parallel: bool | None = None) -> KernelRun:
    """Run the robots ``scs`` (one shape, checked by the batch runner) on the kernel.

    ``plants`` are their fresh single plants (their events and encoder noise generators
    are used; the generators advance as the single runs' do). ``parallel``: None picks
    by the number of robots (a group of :data:`LANES` for each thread).

    Raises:
        NumbaMissing: numba is not installed.
        KernelUnsupported: see :func:`check_supported`.
    """
    if numba is None:
        raise NumbaMissing()
    check_supported(scs)
    n = len(scs)
    first = scs[0]
    dt = float(first.period_s)
    n_steps = int(round(first.scenario.duration_s / dt))
    settle = float(first.scenario.metrics.settle_s)
    subs = {p.options.substeps for p in plants}
    if len(subs) != 1:
        raise ValueError("batch plants must share substeps")
    substeps = subs.pop()
    laws = {_law_code(s.controller) for s in scs}
    if len(laws) != 1:
        raise ValueError("batch robots must share the torque law and its form")
    law = laws.pop()
    kinds = {s.scenario.reference.kind for s in scs}
    if len(kinds) != 1:
        raise ValueError(f"batch references must be of one kind, got {sorted(kinds)}")
    kind = REF_KINDS[kinds.pop()]
    refs = [s.scenario.reference for s in scs]
    shared = all(r == refs[0] for r in refs)
    prm = np.zeros((n, P_COLS))
    st = np.zeros((n, S_COLS))
    gst = _ident_start(n)
    ist = np.zeros((n, I_COLS), dtype=np.int64)
    for i, (s, pl) in enumerate(zip(scs, plants)):
        _pack_robot(i, s, pl, dt, prm, st)
    pulses, coefs, pay_at, ring, params = _plant_tables(plants, ist)
    if law == LAW_RBF:
        units = {s.controller.rbf.n_units for s in scs}
        if len(units) != 1:
            raise ValueError(f"batch RBF networks must have one size, got {sorted(units)}")
        centres = np.array([s.controller.rbf.centres for s in scs], dtype=float)
        weights = np.array([[[float(s.controller.rbf.initial_weight)] * 2] * centres.shape[1]
                            for s in scs], dtype=float)
        for i in range(n):  # |W|_F^2 summed row by row, as the law keeps it
            n2 = 0.0
            for w0, w1 in weights[i].tolist():
                n2 += w0 * w0 + w1 * w1
            st[i, S_N2] = n2
    else:
        centres = weights = np.zeros((n, 0, 2))
    noisy = [i for i, pl in enumerate(plants) if pl.encoders[0].spec.vel_noise_turns_s > 0.0]
    gens = [(plants[i].encoders[0]._rng, plants[i].encoders[1]._rng,
             plants[i].encoders[0].spec.vel_noise_turns_s) for i in noisy]
    block = min(BLOCK, max(1, n_steps))
    noise = np.zeros((block, n, 2)) if noisy else np.zeros((1, 1, 2))
    ref = np.zeros((block, F_COLS)) if shared else np.zeros((0, F_COLS))
    rec = np.full((n_steps, n, N_COLUMNS), np.nan) if record else None
    rec_dummy = np.zeros((1, 1, N_COLUMNS))
    f, threads = _kernel(n, parallel)
    t0 = time.perf_counter()
    _call_empty(f)
    compile_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    c = refs[0]
    for k0 in range(0, n_steps, block):
        n_k = min(block, n_steps - k0)
        for i, (g_r, g_l, sd) in zip(noisy, gens):  # each encoder's own stream, in order
            noise[:n_k, i, 0] = [g_r.gauss(0.0, sd) for _ in range(n_k)]
            noise[:n_k, i, 1] = [g_l.gauss(0.0, sd) for _ in range(n_k)]
        if shared:
            _reference_table(kind, float(c.centre[0]), float(c.centre[1]),
                             float(c.amplitude_m), 2.0 * math.pi / c.period_s,
                             float(c.speed_m_s), k0, n_k, dt, ref)
        f(k0, n_k, dt, settle, law, kind, shared, record, int(substeps), prm, ist, st,
          gst, centres, weights, ring, pulses, coefs, pay_at, noise, ref,
          rec[k0:k0 + n_k] if rec is not None else rec_dummy)
    wall = time.perf_counter() - t0
    return KernelRun(
        rec=rec, sq_sum=st[:, S_SQ_SUM].copy(), err_max=st[:, S_ERR_MAX].copy(),
        tau_max=st[:, S_TAU_MAX].copy(), weights=weights,
        weight_norm=np.sqrt(st[:, S_N2]), update_count=ist[:, I_UPDATES].copy(),
        plant_state=st[:, S_X:S_PL + 1].T.copy(), plant_t_s=float(st[0, S_T_PLANT]),
        payloads_applied=ist[:, I_PAYLOADS].copy(),
        true_params=[par[int(j)] for par, j in zip(params, ist[:, I_PAYLOADS])],
        applied_torque_nm=st[:, [S_APPLIED_R, S_APPLIED_L]].T.copy(),
        odometry=st[:, [S_OX, S_OY, S_OTH, S_OV, S_OW]].T.copy(),
        gain_estimate=gst[:, [G_RHO_V, G_RHO_W]].copy(), wall_s=wall,
        compile_s=compile_s, threads=threads)
