"""Where each number of the control step's state sits in its one flat container.

The hot path's kernels (:func:`firmware_py.control.stack.stack_step` and the laws' kernels
it calls) take their state as one flat container of floats: a float64 numpy array when
they are compiled with numba, a list of floats when they run as Python
(:func:`firmware_py.core.jit.buffer_for`). Every block has a fixed position: the stack's
limits, the X_d' filter, Kanayama's law, the RBF law's constants, the input-gain
identifier, then the RBF units (the control cycle's odometry and reference have a container
of their own, at the end). A law's object on its own (a PD law's filter, a test's
identifier) holds a container just long enough for its block, at the same position, so
that its kernels are the same; in the control stack the laws share the stack's container.
Fixed positions let the kernels index with constants, which is what keeps the
interpreter's form as fast as attribute access (an offset added at every access costs
about a tenth of a microsecond per ten accesses).
"""

from __future__ import annotations

from typing import Any


class Slot:
    """An attribute that is one number of its object's state block (``obj._s``) at a fixed
    position: read as ``cast`` (float, or int for a count), written as a float; read-only
    unless ``writable``. What the laws' objects show of the block the kernels work on."""

    __slots__ = ("index", "cast", "writable", "doc")

    def __init__(self, index: int, doc: str, *, cast: type = float,
                 writable: bool = True) -> None:
        self.index = index
        self.cast = cast
        self.writable = writable
        self.doc = doc

    @property
    def __doc__(self) -> str:  # type: ignore[override]  # help() and Sphinx read it
        return self.doc

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        if obj is None:
            return self
        return self.cast(obj._s[self.index])

    def __set__(self, obj: Any, value: float) -> None:
        if not self.writable:
            raise AttributeError("read-only: the kernels write it")
        obj._s[self.index] = float(value)

# --- the stack: wheel radius r m, half track R m, the wheel-speed limit rad/s, the
# acceleration limit m/s^2 (0 = off), the last v_d m/s, the torque limit Nm -------------
S_R, S_BIG_R, S_WHEEL_MAX, S_ACCEL, S_VD_PREV, S_TORQUE_LIM = range(6)

# --- a filtered derivative pair (filters.FilteredDerivativePair): tau s, the previous
# samples (a, b), the derivatives (a', b'), primed (1.0) or not -------------------------
D_TAU, D_PA, D_PB, D_DA, D_DB, D_PRIMED = range(6, 12)
D_END = 12

# --- Kanayama's law: the gains kx 1/s, ky 1/m^2, kth 1/m; the last errors e_x m, e_y m,
# e_theta rad --------------------------------------------------------------------------
K_KX, K_KY, K_KTH, K_EX, K_EY, K_ETH = range(D_END, D_END + 6)
K_END = D_END + 6

# --- the RBF law's constants and scalar state (rbf_torque) ------------------------------
(R_IV, R_IW,                  # 1/s_1 s/m, 1/s_2 s/rad: the Gaussian widths' inverses
 R_K0, R_K1,                  # K of eq. (12), 1/s
 R_B00, R_B01, R_B10, R_B11,  # Bu^-1 of the nominal robot (eq. 10, 12)
 R_GAIN,                      # -F (+F with the printed sign): -F dt = R_GAIN dt
 R_DECAY,                     # F sigma, 1/s (sigma-modification); 0 = off
 R_BOUND,                     # the projection's bound on |W|_F; 0 = off
 R_GAIN_ON,                   # 1.0 when rho_hat is learnt (gain_adapt)
 R_GV, R_GW,                  # the gradient law's gamma_v, gamma_w
 R_LO, R_HI,                  # rho_hat's projection
 R_GATE_V, R_GATE_W,          # the gradient law's gate on |e|, m/s, rad/s (inf = always)
 R_ID_GATE_V, R_ID_GATE_W,    # the identifier's gate on |e|
 R_RHO_V, R_RHO_W,            # rho_hat
 R_N2,                        # |W|_F^2, kept with W
 R_COUNT,                     # the number of updates of W
 R_N_UNITS,                   # n, the number of units
 R_ID,                        # 1.0 when the identifier runs (gain_law: identifier)
 ) = range(K_END, K_END + 26)
R_END = K_END + 26

# --- the input-gain identifier (gain_identifier.GainIdentifier) --------------------------
(G_RHO_V, G_RHO_W, G_PRIMED, G_UV, G_UW, G_XV, G_XW, G_H, G_N, G_PEND_H, G_PEND_N,
 G_INFO_V, G_INFO_W,
 # constants: tau s, T s, the gate's information excitation^2 T per channel, rho's
 # projection, (b_v, b_w) of the nominal Bu, the torque limit Nm
 G_TAU, G_FORGET, G_MIN_V, G_MIN_W, G_LO, G_HI, G_BV, G_BW, G_LIM,
 # psi at the last step: v, w^2, tanh(v/.), w, v w, tanh(w/.)
 G_P0, G_P1, G_P2, G_P3, G_P4, G_P5,
 # the filter states: F[psi] (6), F[1], F[u_v], F[u_w]
 G_Q0, G_Q1, G_Q2, G_Q3, G_Q4, G_Q5, G_Q6, G_Q7, G_Q8,
 # the block sums: the nine filter states, then y_v, y_w
 G_S0, G_S1, G_S2, G_S3, G_S4, G_S5, G_S6, G_S7, G_S8, G_S9, G_S10,
 ) = range(R_END, R_END + 48)
G_PEND = R_END + 48  # the block before (11 sums), pending
G_R_V = G_PEND + 11  # R of each channel, packed lower triangle (15)
G_R_W = G_R_V + 15
G_TH_V = G_R_W + 15  # theta_hat of each channel (5)
G_TH_W = G_TH_V + 5
G_END = G_TH_W + 5

#: The RBF units: unit i at U_0 + 4 i, its centre (c_i1 m/s, c_i2 rad/s), then W's row
#: (W_i1, W_i2); they are the last block and run to the container's end (the RBF law's
#: and the stack's containers are U_0 + 4 n floats long).
U_0 = G_END
if U_0 != max(K_END, R_END, G_END):  # the units' loop runs from U_0 to the container's end
    raise ImportError("control.layout: the RBF units must be the stack's last block")

# === the control cycle's own container (control/cycle.py), beside the stack's =============
# Odometry and the reference sample, with the period's record row; the cycle's kernels
# take both containers. First the record row, the numbers a log row of a period holds, in
# the order of the scenario runner's columns: t s, the odometry's pose (x m, y m,
# theta rad), the reference point (x_r m, y_r m), the position error (x_r - x, y_r - y) m,
# the odometry's body speeds (v m/s, w rad/s), X_d (v_d m/s, w_d rad/s), the torques
# (tau_R, tau_L) Nm, Kanayama's e_x m and e_theta rad, |W|_F. The odometry and reference
# kernels keep their outputs there (O_X .. O_W, F_X, F_Y).
(C_T, O_X, O_Y, O_TH, F_X, F_Y, C_EX, C_EY, O_V, O_W, C_VD, C_WD, C_TR, C_TL, C_E1, C_ETH,
 C_WN) = range(17)
C_0, C_END = 0, 17
# then X_d' (m/s^2, rad/s^2) and the guard's verdict (1.0 = ok) of the last step
C_DVD, C_DWD, C_OK = range(C_END, C_END + 3)
# --- odometry (control/odometry.py): the last wheel positions (turns), primed (1.0) or
# not, the wheel radius r m and the track D m
O_PREV_R, O_PREV_L, O_PRIMED, O_RADIUS, O_TRACK = range(C_END + 3, C_END + 8)
# --- the reference (control/references.py): its kind (an index of REF_KINDS), centre
# (c_x, c_y) m, amplitude a m, W = 2 pi/T rad/s, speed m/s, the control time of its
# t = 0 s; the sample's velocity (x_r', y_r') m/s and acceleration (x_r'', y_r'') m/s^2
(F_KIND, F_CX, F_CY, F_AMP, F_W, F_SPEED, F_T0, F_DX, F_DY, F_DDX, F_DDY
 ) = range(C_END + 8, C_END + 19)
CYCLE_END = C_END + 19
