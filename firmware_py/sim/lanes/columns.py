"""The batch kernel's sizes, codes and array columns: the per-robot parameter, state,
integer and identifier arrays and the shared reference table, shared by its stages, its
period loop and the code that packs the robots into them."""

from __future__ import annotations

import math

from firmware_py.control import layout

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
LANE_ROWS, LANE_INT_ROWS, LANE_FLAG_ROWS = 173, 9, 5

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
# --- columns of the per-robot identifier state (N, G_COLS): the single form's identifier
# block (control/layout.py's G_ positions less R_END), so that a robot's row is what
# gain_identifier.identifier_commit works on at offset 0 ------------------------------
(G_RHO_V, G_PRIMED, G_UV, G_UW, G_XV, G_XW, G_H, G_N, G_PEND_N, G_INFO_V, G_INFO_W,
 G_FORGET, G_MIN_V, G_MIN_W, G_LO, G_HI, G_P, G_Q, G_SUM, G_PEND, G_R_V, G_R_W, G_TH_V,
 G_TH_W, G_COLS) = (g - layout.R_END for g in (
    layout.G_RHO_V, layout.G_PRIMED, layout.G_UV, layout.G_UW, layout.G_XV, layout.G_XW,
    layout.G_H, layout.G_N, layout.G_PEND_N, layout.G_INFO_V, layout.G_INFO_W,
    layout.G_FORGET, layout.G_MIN_V, layout.G_MIN_W, layout.G_LO, layout.G_HI, layout.G_P0,
    layout.G_Q0, layout.G_S0, layout.G_PEND, layout.G_R_V, layout.G_R_W, layout.G_TH_V,
    layout.G_TH_W, layout.G_END))
G_RHO_W = G_RHO_V + 1
if not (G_Q == G_P + 6 and G_SUM == G_Q + 9):  # the kernel loads P, Q, SUM as one run
    raise ImportError("the identifier's psi, filters and sums are not contiguous")
# The learnt input gain's laws as the kernel's codes (P_RHO_LAW).
RHO_OFF, RHO_IDENT, RHO_GRADIENT = 0, 1, 2
#: Record columns (:data:`firmware_py.sim.runner.COLUMNS`): 20.
N_COLUMNS = 20
