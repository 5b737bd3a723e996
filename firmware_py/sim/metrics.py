"""Figures of merit of a run, from its full-rate time series.

RMS position error is the paper's (Section VI.C): sqrt(sum(e_x^2 + e_y^2) / N) over the
samples of a window. Recovery time after a disturbance: from the start of the push until
the position error is back inside ``recovery_band_m`` and stays there ``recovery_hold_s``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from firmware_py.core.robot import RobotParams
from firmware_py.scenario.spec import MetricsSpec
from sim_target.physics.events import EventSpec


def rms(a: np.ndarray) -> float:
    return float(math.sqrt(np.mean(np.square(a)))) if a.size else float("nan")


def rms_pos(ex: np.ndarray, ey: np.ndarray) -> float:
    return float(math.sqrt(np.mean(ex * ex + ey * ey))) if ex.size else float("nan")


def recovery_time(t: np.ndarray, err: np.ndarray, t0: float, band: float, hold: float,
                  horizon: float) -> float | None:
    """Seconds after ``t0`` until ``err`` < band for ``hold`` s; None if not within horizon."""
    sel = (t >= t0) & (t <= t0 + horizon + hold)
    tt, ee = t[sel], err[sel]
    if tt.size == 0:
        return None
    inside = ee < band
    dt = float(tt[1] - tt[0]) if tt.size > 1 else 0.0
    need = max(1, int(round(hold / dt))) if dt > 0 else 1
    if inside.all():
        return 0.0
    run = 0
    for i in range(inside.size):
        run = run + 1 if inside[i] else 0
        if run >= need:
            start = i - need + 1
            if tt[start] - t0 > horizon:
                return None
            return float(tt[start] - t0)
    return None


def summarise(cols: dict[str, np.ndarray], spec: MetricsSpec, events: tuple[EventSpec, ...],
              duration_s: float) -> dict[str, Any]:
    t, ex, ey = cols["t_s"], cols["ex_m"], cols["ey_m"]
    err = np.hypot(ex, ey)
    ev, ew = cols["vd_m_s"] - cols["v_m_s"], cols["wd_rad_s"] - cols["w_rad_s"]
    tr, tl = cols["tau_r_nm"], cols["tau_l_nm"]
    after = t >= spec.settle_s
    vafter = t >= spec.vel_settle_s
    out: dict[str, Any] = {
        "rms_pos_err_m": rms_pos(ex, ey),
        "rms_pos_err_after_settle_m": rms_pos(ex[after], ey[after]),
        "max_pos_err_m": float(err.max()),
        "max_pos_err_after_settle_m": float(err[after].max()) if after.any() else float("nan"),
        "final_pos_err_m": float(err[-1]),
        "peak_torque_nm": float(max(np.abs(tr).max(), np.abs(tl).max())),
        "peak_torque_after_vel_settle_nm": float(
            max(np.abs(tr[vafter]).max(), np.abs(tl[vafter]).max())) if vafter.any() else 0.0,
        "rms_torque_nm": float(math.sqrt(0.5 * (np.mean(tr * tr) + np.mean(tl * tl)))),
        "rms_vel_err_m_s": rms(ev[vafter]),
        "rms_angvel_err_rad_s": rms(ew[vafter]),
        "settle_s": spec.settle_s,
        "vel_settle_s": spec.vel_settle_s,
    }
    if "x_true_m" in cols:
        etx = cols["x_ref_m"] - cols["x_true_m"]
        ety = cols["y_ref_m"] - cols["y_true_m"]
        out["rms_pos_err_true_after_settle_m"] = rms_pos(etx[after], ety[after])
        out["odometry_drift_final_m"] = float(math.hypot(cols["x_m"][-1] - cols["x_true_m"][-1],
                                                         cols["y_m"][-1] - cols["y_true_m"][-1]))
    windows = []
    for t0, t1 in spec.windows_s:
        sel = (t >= t0) & (t < t1)
        windows.append({"t0_s": t0, "t1_s": t1, "rms_pos_err_m": rms_pos(ex[sel], ey[sel]),
                        "rms_vel_err_m_s": rms(ev[sel]), "rms_angvel_err_rad_s": rms(ew[sel])})
    out["windows"] = windows
    pushes = []
    for e in events:
        if e.kind == "payload":
            continue
        horizon = duration_s - e.at_s
        rec = recovery_time(t, err, e.at_s, spec.recovery_band_m, spec.recovery_hold_s, horizon)
        sel = (t >= e.at_s) & (t < e.at_s + 20.0)
        pushes.append({"at_s": e.at_s, "kind": e.kind, "recovery_s": rec,
                       "peak_err_after_m": float(err[sel].max()) if sel.any() else float("nan"),
                       "peak_torque_after_nm": float(max(np.abs(tr[sel]).max(),
                                                         np.abs(tl[sel]).max()))
                       if sel.any() else 0.0})
    out["disturbances"] = pushes
    loads = sorted((e for e in events if e.kind == "payload"), key=lambda e: e.at_s)
    payloads = []
    for i, e in enumerate(loads):
        start = max(spec.settle_s, loads[i - 1].at_s) if i else spec.settle_s
        stop = loads[i + 1].at_s if i + 1 < len(loads) else math.inf
        before = (t >= start) & (t < e.at_s)
        post = (t >= e.at_s) & (t < stop)
        payloads.append({"at_s": e.at_s, "mass_kg": e.mass_kg,
                         "rms_before_m": rms_pos(ex[before], ey[before]),
                         "rms_after_m": rms_pos(ex[post], ey[post]),
                         "rms_vel_err_after_m_s": rms(ev[post])})
    if payloads:  # each change: before it (since the previous one) and after (to the next)
        out["payload"] = payloads[0]
        out["payloads"] = payloads
    return out


def rms_trend(t: np.ndarray, ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    """Running RMS position error, sqrt(cumsum(e^2)/n) (the paper's Fig. 14)."""
    n = np.arange(1, t.size + 1)
    return np.sqrt(np.cumsum(ex * ex + ey * ey) / n)


def gain_figures(estimate: tuple[float, float], nominal: RobotParams, true: RobotParams
                 ) -> dict[str, float]:
    """The learnt input gain rho_hat against the true one (beyond the paper): rho_j is the
    true robot's effective mass (v) and yaw inertia (w) over the nominal robot's,
    rho_v = b_v,nominal / b_v,true and rho_w = b_w,nominal / b_w,true (Bu of eq. 10); the
    errors are relative, (rho_hat - rho) / rho."""
    nb, tb = nominal.bu, true.bu
    tv, tw = nb[0][0] / tb[0][0], nb[1][0] / tb[1][0]
    ev, ew = estimate
    return {"rho_v": ev, "rho_w": ew, "true_rho_v": tv, "true_rho_w": tw,
            "rel_err_v": (ev - tv) / tv, "rel_err_w": (ew - tw) / tw}
