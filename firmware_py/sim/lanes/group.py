"""The batch kernel's period loop: :func:`_group` advances one group of
:data:`~firmware_py.sim.lanes.columns.LANES` robots, one per lane, through a block of
control periods; :func:`_advance_parallel` and :func:`_advance_serial` run every group
(see :mod:`firmware_py.sim.batch_jit`)."""

from __future__ import annotations

import math

import numpy as np

from firmware_py.control.gain_identifier import (
    COULOMB_V_M_S,
    COULOMB_W_RAD_S,
    SOLVE_PERIOD_S,
    identifier_commit,
    lowpass_step,
    lowpass_step_trapezoid,
)
from firmware_py.control.pd_torque import pd_torques
from firmware_py.control.rbf_torque import (
    gain_gradient_step,
    rbf_exponent,
    rbf_torques,
    rbf_weight_step,
)
from firmware_py.control.stack import limit_speeds
from firmware_py.core.lane_math import exp_lanes, tanh_lanes
from firmware_py.sim.lanes.columns import (
    F_COS_H,
    F_HEADING,
    F_SIN_H,
    F_TURN,
    F_VR,
    F_X,
    F_Y,
    G_H,
    G_N,
    G_P,
    G_PEND_N,
    G_PRIMED,
    G_RHO_V,
    G_RHO_W,
    G_SUM,
    G_UV,
    G_UW,
    G_XV,
    G_XW,
    I_COEF_0,
    I_DELAY,
    I_PAY_0,
    I_PAY_1,
    I_PAYLOADS,
    I_PULSE_0,
    I_PULSE_1,
    I_SLOT,
    I_UPDATES,
    LANE_FLAG_ROWS,
    LANE_INT_ROWS,
    LANE_ROWS,
    LANES,
    LAW_PD_LITERAL,
    LAW_RBF,
    P_ACCEL,
    P_AMP,
    P_B00,
    P_B01,
    P_B10,
    P_B11,
    P_BIG_R,
    P_BOUND,
    P_CPR,
    P_CX,
    P_CY,
    P_ENC_TAU,
    P_GAIN,
    P_ID_BV,
    P_ID_BW,
    P_ID_GATE_V,
    P_ID_GATE_W,
    P_ID_LIM,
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
    REANCHOR,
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
    S_PD_DA,
    S_PD_DB,
    S_PD_PA,
    S_PD_PB,
    S_PL,
    S_PR,
    S_PREV_L,
    S_PREV_R,
    S_PSIN,
    S_SIN,
    S_SQ_SUM,
    S_T_PLANT,
    S_TAU_MAX,
    S_TH,
    S_V,
    S_VD_PREV,
    S_VF_L,
    S_VF_R,
    S_W,
    S_X,
    S_XD_DA,
    S_XD_DB,
    S_XD_PA,
    S_XD_PB,
    S_Y,
    TWO_PI,
)
from firmware_py.sim.lanes.stages import (
    _clip,
    _delay,
    _derivative,
    _encoder,
    _feedforward,
    _guard,
    _ident_applied,
    _jit,
    _kanayama,
    _lane,
    _odometry,
    _prange,
    _pulses,
    _record,
    _reference,
    _rk4,
    _rk4_inputs,
    _rk4_step,
    _row,
    _store,
    _wrap,
)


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
                oy[ln], oth[ln], c_th[ln], s_th[ln], r_n[ln], track[ln], k > 0, True)
            large += 0 if ok else 1
        if large:
            for ln in range(nl):
                ox[ln], oy[ln], oth[ln], c_th[ln], s_th[ln], ov[ln], ow[ln], ok = _odometry(
                    pos_r[ln], pos_l[ln], vel_r[ln], vel_l[ln], prev_r[ln], prev_l[ln],
                    keep9[0, ln], keep9[1, ln], keep9[2, ln], keep9[3, ln], keep9[4, ln],
                    r_n[ln], track[ln], k > 0, False)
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
                    n_xv = lowpass_step(xv[ln], a, o_v)
                    n_xw = lowpass_step(xw[ln], a, o_w)
                    # F[psi], psi = (v, w^2, tanh_v, w, v w, tanh_w) by the trapezoid
                    n0 = lowpass_step_trapezoid(f0[ln], a, ps0[ln], o_v)
                    n1 = lowpass_step_trapezoid(f1[ln], a, ps1[ln], w2)
                    n2_ = lowpass_step_trapezoid(f2[ln], a, ps2[ln], t_v)
                    n3 = lowpass_step_trapezoid(f3[ln], a, ps3[ln], o_w)
                    n4 = lowpass_step_trapezoid(f4[ln], a, ps4[ln], vw)
                    n5 = lowpass_step_trapezoid(f5[ln], a, ps5[ln], t_w)
                    n6 = lowpass_step(f6[ln], a, 1.0)
                    n7 = lowpass_step(f7[ln], a, uv[ln])
                    n8 = lowpass_step(f8[ln], a, uw[ln])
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
                if n_end:  # the block's end: its least squares (identifier_commit) on the row
                    for ln in range(m):
                        if block_end[ln]:
                            g = gst[b + ln]
                            for col in range(11):
                                g[G_SUM + col] = zf[sums + col, ln]
                            g[G_H], g[G_N] = blk_h[ln], blk_n[ln]
                            identifier_commit(g, 0)
                            for col in range(11):
                                zf[sums + col, ln] = 0.0
                            blk_h[ln] = blk_n[ln] = 0.0
                            rho_v[ln], rho_w[ln] = g[G_RHO_V], g[G_RHO_W]
            # RBF law, eq. (12), (22): the units one by one, the lanes in each
            for ln in range(nl):
                acc0[ln] = acc1[ln] = m2[ln] = 0.0
            for u in range(n_units):
                for ln in range(nl):
                    z[ln] = rbf_exponent(ov[ln], ow[ln], cen_v[u, ln], cen_w[u, ln], iv[ln],
                                         iw[ln])
                exp_lanes(z, p_u, nl, work)
                for ln in range(nl):
                    p = p_u[ln]
                    w0, w1 = w_v[u, ln], w_w[u, ln]
                    acc0[ln] += p * w0
                    acc1[ln] += p * w1
                    u0, u1 = rbf_weight_step(w0, w1, keep[ln], p, ev[ln], ew[ln], gain[ln])
                    w0 = u0 if adapt[ln] else w0
                    w1 = u1 if adapt[ln] else w1
                    w_v[u, ln], w_w[u, ln] = w0, w1
                    m2[ln] += w0 * w0 + w1 * w1
            n_proj = 0
            for ln in range(nl):
                n2[ln] = m2[ln] if adapt[ln] else n2[ln]
                proj = adapt[ln] & (bound[ln] > 0.0) & (math.sqrt(n2[ln]) > bound[ln])
                n_proj += 1 if proj else 0
            if n_proj:  # the projection onto |W|_F <= bound (as rbf_update projects)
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
                tr[ln], tl[ln], y0[ln], y1[ln] = rbf_torques(
                    acc0[ln], acc1[ln], xd_da[ln], xd_db[ln], ev[ln], ew[ln], rho_v[ln],
                    rho_w[ln], k_v[ln], k_w[ln], b00[ln], b01[ln], b10[ln], b11[ln])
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
                    lo, hi = rho_lo[ln], rho_hi[ln]
                    rv = gain_gradient_step(rho_v[ln], rho_gv[ln], ev[ln], y0[ln], lo, hi)
                    rw = gain_gradient_step(rho_w[ln], rho_gw[ln], ew[ln], y1[ln], lo, hi)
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


