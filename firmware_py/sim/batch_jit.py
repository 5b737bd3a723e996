"""The batch runner's compiled kernel: N robots of one scenario shape in lanes, with numba.

One control period of one robot, stage by stage, and where each stage's equations live:

    read encoders (quantise, filter, noise)     :mod:`sim_target.physics.encoder`
    odometry, eq. (2) at the midpoint heading   :mod:`firmware_py.control.odometry`
    reference sample at t                       :mod:`firmware_py.control.references`
    Kanayama's law (replacing eq. 4-6)          :func:`~firmware_py.control.kanayama.
                                                kanayama_speeds`, ``reference_feedforward``
    wheel-speed / acceleration limits, X_d'     :func:`~firmware_py.control.stack.
                                                limit_speeds`, :func:`~firmware_py.control.
                                                filters.filtered_derivative`
    RBF law, eq. (12), (22), sigma leak,        :mod:`firmware_py.control.rbf_torque`
      projection, the learnt input gain         (``rbf_exponent``, ``rbf_weight_step``,
                                                ``rbf_torques``, ``gain_gradient_step``),
                                                :mod:`firmware_py.control.gain_identifier`
                                                (``lowpass_step``, ``identifier_commit``)
      | stable or literal PD                    :func:`~firmware_py.control.pd_torque.
                                                pd_torques`
    finite guard and saturation                 :func:`~firmware_py.control.torque_guard.
                                                guard_torques`
    plant step: delay line, torque limits,      :mod:`sim_target.physics.plant`,
      pulses, payloads, RK4 of eq. (7)-(10)     :mod:`firmware_py.core.dynamics`

The stages whose entry names a function call that function (a
:func:`~firmware_py.core.jit.equation`, inlined here with this kernel's compile options;
the odometry calls :func:`~firmware_py.core.robot.body_from_wheels`); the encoders'
sampling and the RK4 are still written here beside their single forms (not done yet: see
docs/architecture.md). Robot i of a batch
gives the numbers of ``run_scenario(scenarios[i])`` to 1e-9 in every column
(``tests/unit/test_batch_jit.py``; measured: below 2e-14 over 3 s).

**Robots in lanes** (:func:`_group`). :data:`LANES` = 16 robots advance together, one per
lane: every quantity of their state is a lane array (a row of one buffer), and every stage
of the period is a loop over the lanes that LLVM vectorises (four robots per AVX2
instruction). For that a loop has no call that is not inlined (hence lane_math's exp and
tanh and the series rotation, :func:`_rotate_series`), no branch that differs between
lanes (selects: both sides formed, one kept) and no division check (numpy's error model).
What happens to one robot now and then is a scalar pass over the lanes after the vector
one: a payload change, a pulse, the delay line, the identifier's restart and block end
(:func:`~firmware_py.control.gain_identifier.identifier_commit`), the projection. The
groups are split over the threads.

Where the arithmetic departs from the single runs' (each by a few ulp per operation):

- **Small rotations instead of cos and sin.** The RK4 stages' headings differ from the
  step's start heading by d = h/2 w, h/2 w_2, h w_3, and the next step's by
  h/6 (w + 2 w_2 + 2 w_3 + w_4); their cos and sin are (cos theta, sin theta) rotated by
  d with the Taylor series of cos d and sin d (:func:`_rotate`). The odometry's midpoint
  and new heading are rotated the same way, and Kanayama's cos(e_theta), sin(e_theta)
  come from the cos and sin of theta_r and theta. Fresh cos and sin every
  :data:`REANCHOR` periods keep the rounding from accumulating; an increment of 1/64 rad
  or more runs that stage again with libm's cos and sin.
- **Multiplications by reciprocals** of the run's constants in the encoders and the RK4:
  1/r, 1/2pi, 1/cpr (after the floor: exact for a power of two). The encoders' turns =
  sign phi/2pi is still divided: it is floored to counts.
- **Fused multiply-add** (numba's ``fastmath={'contract'}``, nothing else of fastmath:
  NaN, inf and signed zeros keep their IEEE meaning, so the finite guards act as in the
  single modules).
- **exp and tanh of** :mod:`firmware_py.core.lane_math`: within 1 ulp of libm's exp and
  2 ulp of its tanh.
- **numpy's error model**: a float division by zero gives inf or NaN instead of raising;
  every divisor on the loop is a validated setting or guarded as in the single modules.

Of these only an encoder count could differ beyond rounding: a floored position within a
few ulp of a count boundary (about 1e-11 of the samples at 8192 counts per turn) could be
counted one count off the single run's; the tests would see a 1e-4 difference in a pose
column. The measurements of this layout against the ones before it are in
docs/performance.md ("The kernel in lanes").

What the kernel runs comes from the law registry (:attr:`firmware_py.control.registry.
LawEntry.lanes`); any other law, and any setting the kernel does not implement (a field of
a law's settings that is not at its default), is refused by name
(:class:`KernelUnsupported`), never ignored. numba is optional (the ``fast`` extra): without
it this module still imports (:data:`AVAILABLE` is False) and :func:`run_kernel` raises
:class:`NumbaMissing`. The compiled code is cached in the folder versioned by the kernels'
sources (:mod:`firmware_py.core.jit`), so only the first run after an install or an edit
compiles it.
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

from firmware_py.control.gain_identifier import (
    RIDGE,
)
from firmware_py.control.kanayama import KanayamaGains
from firmware_py.control.pd_torque import PdConfig
from firmware_py.control.rbf_torque import RbfConfig
from firmware_py.control.registry import KINEMATIC_LAWS, TORQUE_LAWS
from firmware_py.control.stack import LimitsConfig
from firmware_py.core import jit
from firmware_py.core.dynamics import Dynamics
from firmware_py.sim.lanes.columns import (
    BLOCK,
    F_COLS,
    G_COLS,
    G_FORGET,
    G_HI,
    G_INFO_V,
    G_INFO_W,
    G_LO,
    G_MIN_V,
    G_MIN_W,
    G_R_V,
    G_R_W,
    G_RHO_V,
    G_RHO_W,
    G_TH_V,
    G_TH_W,
    I_COEF_0,
    I_COLS,
    I_DELAY,
    I_PAY_0,
    I_PAY_1,
    I_PAYLOADS,
    I_PULSE_0,
    I_PULSE_1,
    I_UPDATES,
    LANES,
    LAW_PD_LITERAL,
    LAW_PD_STABLE,
    LAW_RBF,
    N_COLUMNS,
    P_ACCEL,
    P_AMP,
    P_B00,
    P_B01,
    P_B10,
    P_B11,
    P_BIG_R,
    P_BOUND,
    P_COLS,
    P_CPR,
    P_CX,
    P_CY,
    P_ENC_TAU,
    P_GAIN,
    P_ID_BV,
    P_ID_BW,
    P_ID_FORGET,
    P_ID_GATE_V,
    P_ID_GATE_W,
    P_ID_LIM,
    P_ID_MIN_V,
    P_ID_MIN_W,
    P_ID_TAU,
    P_IV,
    P_IW,
    P_K0,
    P_K1,
    P_KEEP,
    P_KTH,
    P_KV,
    P_KVD,
    P_KW,
    P_KWD,
    P_KX,
    P_KY,
    P_NOISY,
    P_OMEGA,
    P_PLANT_LIM,
    P_R,
    P_RHO_GATE_V,
    P_RHO_GATE_W,
    P_RHO_GV,
    P_RHO_GW,
    P_RHO_HI,
    P_RHO_LAW,
    P_RHO_LO,
    P_SIGN_L,
    P_SIGN_R,
    P_SPEED,
    P_TAU_LIM,
    P_TAU_PD,
    P_TAU_XD,
    P_TRACK,
    P_WHEEL_LIM,
    REF_KINDS,
    RHO_GRADIENT,
    RHO_IDENT,
    S_APPLIED_L,
    S_APPLIED_R,
    S_COLS,
    S_COS,
    S_ERR_MAX,
    S_N2,
    S_OTH,
    S_OV,
    S_OW,
    S_OX,
    S_OY,
    S_PCOS,
    S_PL,
    S_PSIN,
    S_SIN,
    S_SQ_SUM,
    S_T_PLANT,
    S_TAU_MAX,
    S_TH,
    S_X,
)
from firmware_py.sim.lanes.group import (
    _advance_parallel,
    _advance_serial,
)
from firmware_py.sim.lanes.stages import (
    _reference_table,
)
from firmware_py.sim.scenario import SimScenario
from sim_target.physics.encoder import EncoderSpec
from sim_target.physics.plant import Plant, PlantOptions

try:  # the optional extra
    import numba
except ImportError:  # pragma: no cover - exercised where numba is missing
    numba = None

__all__ = ["AVAILABLE", "INSTALL", "KernelRun", "KernelUnsupported", "NumbaMissing",
           "check_supported", "compile_kernel", "compile_notice", "run_kernel", "warm"]

#: numba imports and compiling is on: the kernel can run. Its stages inline the laws'
#: equations (:func:`firmware_py.core.jit.equation`), which are numba functions only while
#: compiling is on, so ``RBFBOT_JIT=0`` switches the kernel off too.
AVAILABLE = numba is not None and jit.ENABLED
#: How to get numba.
INSTALL = "pip install -e '.[fast]'"


def unavailable_reason() -> str:
    """Why the kernel cannot run (when :data:`AVAILABLE` is False)."""
    if numba is not None and not jit.ENABLED:
        return "compiling is switched off (RBFBOT_JIT=0)"
    return f"numba is not installed ({INSTALL})"


class KernelUnsupported(ValueError):
    """The scenarios use something the kernel does not implement (the serial engine runs
    them)."""


class NumbaMissing(ImportError):
    """The kernel was asked for, but numba is not installed (or compiling is off)."""

    def __init__(self) -> None:
        super().__init__(f"engine 'jit' needs numba: {unavailable_reason()}")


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


def _ident_settings(gst: np.ndarray, prm: np.ndarray) -> None:
    """The identifier's settings into each robot's row, where identifier_commit reads
    them: T s, the gate's information excitation^2 T per channel, rho_hat's projection."""
    gst[:, G_FORGET] = prm[:, P_ID_FORGET]
    gst[:, G_MIN_V], gst[:, G_MIN_W] = prm[:, P_ID_MIN_V], prm[:, P_ID_MIN_W]
    gst[:, G_LO], gst[:, G_HI] = prm[:, P_RHO_LO], prm[:, P_RHO_HI]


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
    if not AVAILABLE:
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
    if not AVAILABLE:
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
    if not AVAILABLE:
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
    _ident_settings(gst, prm)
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
