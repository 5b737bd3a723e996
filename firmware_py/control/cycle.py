"""The update step of read -> update -> write, shared by the scenario runner and the daemon.

One control period, after the caller has read the drives and before it writes them:

    wheel feedback -> odometry (pose, body speeds) -> reference sample at t
                   -> ControlStack.step (kinematic law -> X_d, X_d' -> torque law -> guard)

:class:`ControlCycle` holds the state this needs (odometry, reference, the stack) and
does no I/O and reads no clock: the caller's loop owns time (``t_s``, ``dt_s``) and the
transport (poll before, send after). The daemon puts its supervisor between
:meth:`observe` and :meth:`act`; the runner calls :meth:`step`, both at once.

Odometry and the reference keep their state in the cycle's flat container (``c``: the
``O_`` and ``F_`` positions of :mod:`~firmware_py.control.layout`), beside the control
stack's (``s``), so that with the fused stack (Kanayama + the RBF law,
:func:`~firmware_py.control.stack.stack_step`) a whole period is one compiled call,
:func:`cycle_step` (:meth:`observe` and :meth:`act` are one each: :func:`observe_step`,
:func:`act_step`). They write the period's record row (the ``C_`` positions), which a
recorder copies in one go (:meth:`ControlCycle.record_buffer`).
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Callable, Sequence
from functools import partial
from typing import Any, Protocol

from firmware_py.control.layout import (
    C_0,
    C_DVD,
    C_DWD,
    C_E1,
    C_END,
    C_ETH,
    C_EX,
    C_EY,
    C_OK,
    C_T,
    C_TL,
    C_TR,
    C_VD,
    C_WD,
    C_WN,
    F_DDX,
    F_DDY,
    F_DX,
    F_DY,
    F_X,
    F_Y,
    K_ETH,
    K_EX,
    O_TH,
    O_V,
    O_W,
    O_X,
    O_Y,
    R_N2,
)
from firmware_py.control.odometry import Odometry, odometry_update
from firmware_py.control.references import (
    Reference,
    ReferenceSpec,
    RefSample,
    RefView,
    reference_sample,
)
from firmware_py.control.stack import ControlStack, StepOut, stack_step
from firmware_py.core.jit import compiled
from firmware_py.core.pymath import hypot_kernel

__all__ = ["RECORD_FIELDS", "ControlCycle", "WheelFeedback", "act_step", "cycle_inputs",
           "cycle_step", "observe_step", "record_rest"]

#: The record row's numbers (the ``C_`` block), in order, with their units.
RECORD_FIELDS = ("t_s", "x_m", "y_m", "theta_rad", "x_ref_m", "y_ref_m", "ex_m", "ey_m",
                 "v_m_s", "w_rad_s", "vd_m_s", "wd_rad_s", "tau_r_nm", "tau_l_nm", "e_s_m",
                 "e_theta_rad", "weight_norm")
assert len(RECORD_FIELDS) == C_END - C_0

RIGHT, LEFT = 0, 1


@compiled
def observe_step(c: Any, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
                 vel_l_turns_s: float, t_s: float, odometry: bool) -> None:
    """:meth:`ControlCycle.observe` on the cycle's container ``c``: odometry from the
    wheels' positions (turns) and speeds (turns/s) unless ``odometry`` is False, then the
    reference at control time ``t_s`` (into the record row's t)."""
    if odometry:
        odometry_update(c, pos_r_turns, pos_l_turns, vel_r_turns_s, vel_l_turns_s)
    reference_sample(c, t_s)
    c[C_T] = t_s


@compiled
def cycle_inputs(c: Any) -> tuple[float, float, float, float, float, float, float, float,
                                  float, float, float]:
    """What the last :func:`observe_step` left for the control step: the pose (x m, y m,
    theta rad), the body speeds (v m/s, w rad/s), the reference's point (m), velocity
    (m/s) and acceleration (m/s^2), in one call (for a stack that is not fused)."""
    return (c[O_X], c[O_Y], c[O_TH], c[O_V], c[O_W], c[F_X], c[F_Y], c[F_DX], c[F_DY],
            c[F_DDX], c[F_DDY])


@compiled
def record_rest(c: Any, vd: float, wd: float, tau_r: float, tau_l: float, e_1: float,
                e_theta: float, weight_norm: float) -> None:
    """The record row's numbers after the time, the pose and the reference point: the
    position error (x_r - x, y_r - y) m, X_d, the torques, the kinematic law's e_x m and
    e_theta rad, |W|_F."""
    c[C_EX], c[C_EY] = c[F_X] - c[O_X], c[F_Y] - c[O_Y]
    c[C_VD], c[C_WD], c[C_TR], c[C_TL] = vd, wd, tau_r, tau_l
    c[C_E1], c[C_ETH], c[C_WN] = e_1, e_theta, weight_norm


@compiled
def act_step(c: Any, s: Any, dt_s: float, adapt: bool
             ) -> tuple[float, float, float, float, float, float, bool]:
    """:meth:`ControlCycle.act` with the fused stack: :func:`~firmware_py.control.stack.
    stack_step` on the stack's container ``s`` for the pose, body speeds and reference
    sample in the cycle's ``c`` (v_r = |r'| by CPython's hypot,
    :mod:`~firmware_py.core.pymath`), then the record row's rest; (v_d, w_d, v_d', w_d',
    tau_R, tau_L, ok) as stack_step returns them."""
    rdx, rdy = c[F_DX], c[F_DY]
    vd, wd, dvd, dwd, tr, tl, ok = stack_step(
        s, c[O_X], c[O_Y], c[O_TH], c[O_V], c[O_W], c[F_X], c[F_Y], rdx, rdy, c[F_DDX],
        c[F_DDY], hypot_kernel(rdx, rdy), dt_s, adapt)
    record_rest(c, vd, wd, tr, tl, s[K_EX], s[K_ETH], math.sqrt(s[R_N2]))
    c[C_DVD], c[C_DWD], c[C_OK] = dvd, dwd, 1.0 if ok else 0.0
    return vd, wd, dvd, dwd, tr, tl, ok


@compiled
def cycle_step(c: Any, s: Any, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
               vel_l_turns_s: float, t_s: float, dt_s: float, adapt: bool
               ) -> tuple[float, float]:
    """A whole period with the fused stack, :func:`observe_step` then :func:`act_step`:
    (tau_R, tau_L) Nm; the rest is in ``c`` (the record row, X_d', the verdict)."""
    observe_step(c, pos_r_turns, pos_l_turns, vel_r_turns_s, vel_l_turns_s, t_s, True)
    out = act_step(c, s, dt_s, adapt)
    return out[4], out[5]


class WheelFeedback(Protocol):
    """One wheel's encoder estimate, in the wheel frame (positive = rolls forward)."""

    pos_turns: float
    vel_turns_s: float


class ControlCycle:
    """Odometry, reference and control stack of one robot (see the module doc).

    Args:
        stack: the control laws.
        start_pose: (x m, y m, theta rad) the odometry starts from.
        reference: the trajectory to follow; :meth:`set_reference` replaces it.
    """

    def __init__(self, stack: ControlStack, start_pose: tuple[float, float, float],
                 reference: ReferenceSpec) -> None:
        nominal = stack.nominal
        self.stack = stack
        self._s: Any = stack.state
        self.odo = Odometry(nominal.wheel_radius_m, nominal.track_width_m, start_pose)
        #: The cycle's container (odometry's, the reference's, the record row).
        self._c: Any = self.odo.state
        self.ref = Reference(reference)
        self.ref.bind(self._c)
        #: The latest reference sample (a view of the container).
        self.rs = RefView(self._c)
        #: A copy of it as plain floats, for a stack that is not fused (cheaper to read).
        self._ref_in = RefSample()
        #: Reference time zero, s of the caller's control time.
        self.ref_t0_s = 0.0

    def set_reference(self, spec: ReferenceSpec, t0_s: float) -> None:
        """Follow ``spec`` from control time ``t0_s`` on (its own t = 0 there)."""
        self.ref = Reference(spec)
        self.ref.bind(self._c, t0_s)
        self.ref_t0_s = t0_s

    @property
    def fused(self) -> bool:
        """Whether a period is the compiled kernels alone (Kanayama + the RBF law; asked
        every period: the daemon switches kinematic laws)."""
        return self.stack.fused

    def observe(self, feedback: Sequence[WheelFeedback], t_s: float,
                odometry: bool = True) -> None:
        """Odometry from the wheels' feedback (right, left; skipped when ``odometry`` is
        False, e.g. while the feedback is not trusted), then the reference at control time
        ``t_s``: :func:`observe_step`."""
        r, lft = feedback[RIGHT], feedback[LEFT]
        observe_step(self._c, r.pos_turns, lft.pos_turns, r.vel_turns_s, lft.vel_turns_s,
                     t_s, odometry)

    def act(self, dt_s: float, adapt: bool = True) -> StepOut:
        """The control step for the last :meth:`observe`; ``dt_s`` is the period to
        integrate over (nominal in lockstep, measured in real time)."""
        stack = self.stack
        if self.fused:
            o = stack.out
            (o.vd, o.wd, o.dvd, o.dwd, o.tau_r, o.tau_l, o.ok) = act_step(
                self._c, self._s, dt_s, adapt)
            return o
        r = self._ref_in
        x, y, th, v, w, r.x, r.y, r.dx, r.dy, r.ddx, r.ddy = cycle_inputs(self._c)
        return stack.step(x, y, th, v, w, r, dt_s, adapt)

    def complete_record(self, out: StepOut) -> None:
        """Fill the rest of the record row after :meth:`act` with a stack that is not
        fused (the fused step writes it itself): X_d and the torques of ``out``, the
        kinematic law's errors, |W|_F (0 without a network)."""
        if self.fused:
            return
        stack = self.stack
        e_1, e_theta = stack.kinematic.tracking_errors()
        rbf = stack.rbf
        record_rest(self._c, out.vd, out.wd, out.tau_r, out.tau_l, e_1, e_theta,
                    rbf.weight_norm if rbf is not None else 0.0)

    def step(self, pos_r_turns: float, pos_l_turns: float, vel_r_turns_s: float,
             vel_l_turns_s: float, t_s: float, dt_s: float, adapt: bool = True
             ) -> tuple[float, float]:
        """:meth:`observe` (odometry on) and :meth:`act` at once, from the wheels' positions
        (turns) and speeds (turns/s): (tau_R, tau_L) Nm. Fused, one compiled call
        (:func:`cycle_step`, which leaves :attr:`ControlStack.out` as it was: the record
        row has the step's numbers)."""
        if self.fused:
            return cycle_step(self._c, self._s, pos_r_turns, pos_l_turns, vel_r_turns_s,
                              vel_l_turns_s, t_s, dt_s, adapt)
        observe_step(self._c, pos_r_turns, pos_l_turns, vel_r_turns_s, vel_l_turns_s, t_s,
                     True)
        o = self.act(dt_s, adapt)
        return o.tau_r, o.tau_l

    def record_buffer(self) -> memoryview | None:
        """The record row (:data:`RECORD_FIELDS`, float64) as a live byte view of the
        cycle's container, for ``array("d").frombytes`` (a copy of the whole row in one
        call), when the container is an array (the kernels compiled); None for a list.
        The row is complete after a fused step (:attr:`fused`), else after
        :meth:`complete_record`; before, it holds the time, the odometry and the reference
        point only."""
        c = self._c
        if isinstance(c, list):
            return None
        return memoryview(c)[C_0:C_END].cast("B")

    def fused_step(self) -> Callable[..., tuple[float, float]] | None:
        """The fused period as one callable, ``(pos_r, pos_l, vel_r, vel_l, t_s, dt_s,
        adapt) -> (tau_R, tau_L)``: :func:`cycle_step` on this cycle's block (what
        :meth:`step` calls, without the method around it), for a loop that runs many; None
        when the stack is not fused."""
        return partial(cycle_step, self._c, self._s) if self.fused else None

    def record_appender(self, buf: array[float]) -> Callable[[], None]:
        """A callable that appends the record row (:data:`RECORD_FIELDS`) to ``buf``: one
        copy of the block's bytes (:meth:`record_buffer`), or of its slice of the list."""
        view = self.record_buffer()
        if view is not None:
            return partial(buf.frombytes, view)
        c, extend = self._c, buf.extend

        def append() -> None:
            extend(c[C_0:C_END])
        return append

    def record_row(self) -> list[float]:
        """The record row as a list (a copy): :meth:`record_buffer`'s numbers."""
        return [float(v) for v in self._c[C_0:C_END]]
