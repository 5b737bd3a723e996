"""Figures like the paper's Figs. 5, 6, 9-14 (needs the optional extra ``plot``: matplotlib)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from firmware_py.sim.metrics import rms_trend  # noqa: E402
from firmware_py.sim.runner import RunResult  # noqa: E402


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def fig5_6_setpoint(runs: list[RunResult], out: Path) -> list[Path]:
    fig, ax = plt.subplots(figsize=(6, 6))
    for r in runs:
        ax.plot(r.col("x_m"), r.col("y_m"), lw=1.2)
        ax.plot(r.col("x_m")[0], r.col("y_m")[0], "o", ms=4)
    ax.plot(*runs[0].resolved.scenario.reference.centre, "k*", ms=12, label="target")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Fig. 5: set point from several start poses",
           aspect="equal")
    ax.grid(True, alpha=0.3)
    ax.legend()
    p5 = _save(fig, out / "fig05_setpoint_paths.png")
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    for r in runs:
        a1.plot(r.col("t_s"), r.col("e_s_m"), lw=1)
        a2.plot(r.col("t_s"), r.col("e_theta_rad"), lw=1)
    a1.set(ylabel="e_s [m]", title="Fig. 6: linear and angular errors")
    a2.set(ylabel="e_theta [rad]", xlabel="t [s]")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    return [p5, _save(fig, out / "fig06_setpoint_errors.png")]


def fig9_11_lemniscate(runs: dict[str, RunResult], out: Path) -> list[Path]:
    r, rp = runs["rbf_kanayama"], runs["rbf_positioning_pd"]
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.plot(r.col("x_ref_m"), r.col("y_ref_m"), "k--", lw=1, label="reference")
    ax.plot(r.col("x_m"), r.col("y_m"), lw=1.2, label="Kanayama + RBF")
    ax.plot(rp.col("x_m"), rp.col("y_m"), lw=1.0, alpha=0.8, label="positioning PD + RBF")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Fig. 9: tracking the lemniscate",
           aspect="equal")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    p9 = _save(fig, out / "fig09_lemniscate_path.png")
    t = r.col("t_s")
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    axs[0].plot(t, r.col("vd_m_s"), "k--", lw=1, label="v_d")
    axs[0].plot(t, r.col("v_m_s"), lw=1, label="v")
    axs[0].set(ylabel="v [m/s]", title="Fig. 10: inputs to the robot (Kanayama + RBF)")
    axs[1].plot(t, r.col("wd_rad_s"), "k--", lw=1, label="w_d")
    axs[1].plot(t, r.col("w_rad_s"), lw=1, label="w")
    axs[1].set(ylabel="w [rad/s]")
    axs[2].plot(t, r.col("tau_r_nm"), lw=1, label="tau_R")
    axs[2].plot(t, r.col("tau_l_nm"), lw=1, label="tau_L")
    axs[2].set(ylabel="torque [Nm]", xlabel="t [s]")
    for a in axs:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8, loc="upper right")
    p10 = _save(fig, out / "fig10_lemniscate_inputs.png")
    fig, axs = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    import numpy as np

    for key, label in (("rbf_kanayama", "Kanayama + RBF"), ("rbf_positioning_pd", "PD-pos + RBF")):
        rr = runs[key]
        axs[0].plot(rr.col("t_s"), np.hypot(rr.col("ex_m"), rr.col("ey_m")), lw=1, label=label)
        axs[1].plot(rr.col("t_s"), rr.col("e_theta_rad"), lw=1, label=label)
        axs[2].plot(rr.col("t_s"), rr.col("vd_m_s") - rr.col("v_m_s"), lw=1, label=label)
    axs[0].set(ylabel="|position error| [m]", yscale="log",
               title="Fig. 11: displacement, angular and velocity errors")
    axs[1].set(ylabel="e_theta [rad]")
    axs[2].set(ylabel="v_d - v [m/s]", xlabel="t [s]")
    for a in axs:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    return [p9, p10, _save(fig, out / "fig11_lemniscate_errors.png")]


def fig12_13_disturbance(runs: dict[str, RunResult], out: Path) -> list[Path]:
    r, p = runs["rbf"], runs["pd"]
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(r.col("x_ref_m"), r.col("y_ref_m"), "k--", lw=1, label="reference")
    ax.plot(r.col("x_m"), r.col("y_m"), lw=1.2, label="RBF")
    ax.plot(p.col("x_m"), p.col("y_m"), lw=1.2, label="PD (stable)")
    for e in r.resolved.plant.config.events:
        k = int(round(e.at_s / r.resolved.period_s))
        ax.annotate(f"push {e.at_s:.0f} s", (r.col("x_m")[k], r.col("y_m")[k]),
                    xytext=(0, 25), textcoords="offset points", arrowprops={"arrowstyle": "->"},
                    fontsize=8)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Fig. 12: tracking when sudden forces act")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    p12 = _save(fig, out / "fig12_disturbance_path.png")
    fig, axs = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    for a, rr, name in ((axs[0], r, "RBF"), (axs[1], p, "PD (stable)")):
        a.plot(rr.col("t_s"), rr.col("tau_r_nm"), lw=0.8, label="tau_R")
        a.plot(rr.col("t_s"), rr.col("tau_l_nm"), lw=0.8, label="tau_L")
        a.set(ylabel=f"{name} torque [Nm]")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    axs[0].set_title("Fig. 13: left and right wheel torques")
    axs[1].set_xlabel("t [s]")
    return [p12, _save(fig, out / "fig13_disturbance_torques.png")]


def fig14_rms(lem: dict[str, RunResult], reboot: dict[str, RunResult], out: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, rr in (("RBF (cold)", reboot["cold"]), ("RBF (warm start after reboot)",
                                                        reboot["warm"]),
                      ("PD (stable)", lem["pd_kanayama"])):
        ax.plot(rr.col("t_s"), rms_trend(rr.col("t_s"), rr.col("ex_m"), rr.col("ey_m")), lw=1.2,
                label=label)
    ax.set(xlabel="t [s]", ylabel="running RMS position error [m]", yscale="log",
           title="Fig. 14: RMS error against time (lemniscate)")
    ax.grid(True, alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return _save(fig, out / "fig14_rms_error.png")


def paper_figures(runs: dict[str, Any], out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = fig5_6_setpoint(runs["setpoint"], out)
    paths += fig9_11_lemniscate(runs["lemniscate"], out)
    paths += fig12_13_disturbance(runs["disturbance"], out)
    paths.append(fig14_rms(runs["lemniscate"], runs["reboot"], out))
    return paths


def push_hour_figure(trace: dict[str, list[float]], out: Path) -> Path:
    """Row 8: the weight norm and the position error over the hour of pushes (1 Hz)."""
    t = np.asarray(trace["t_s"]) / 60.0
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    a.plot(t, trace["weight_norm"], lw=0.8)
    a.set(ylabel="|W|_F", title="one hour of pushes (every 40 s): the weights stay bounded")
    b.plot(t, np.asarray(trace["pos_err_m"]) * 1e3, lw=0.6)
    b.set(xlabel="t [min]", ylabel="position error [mm]", yscale="log")
    return _save(fig, out / "push_hour.png")


def scenario_figure(r: RunResult, out: Path) -> Path:
    """One overview figure for `rbfbot scenario/sil --plot`: path, errors, torques, and for
    a real-time run the measured control periods."""
    realtime = bool(r.summary.get("realtime"))
    fig, axs = plt.subplots(1, 4 if realtime else 3, figsize=(18 if realtime else 14, 4))
    axs[0].plot(r.col("x_ref_m"), r.col("y_ref_m"), "k--", lw=1, label="reference")
    axs[0].plot(r.col("x_m"), r.col("y_m"), lw=1.2, label=r.torque_law)
    axs[0].set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title=r.resolved.scenario.name)
    axs[0].legend(fontsize=8)
    axs[1].plot(r.col("t_s"), rms_trend(r.col("t_s"), r.col("ex_m"), r.col("ey_m")), lw=1)
    axs[1].set(xlabel="t [s]", ylabel="running RMS error [m]", yscale="log")
    axs[2].plot(r.col("t_s"), r.col("tau_r_nm"), lw=0.8, label="tau_R")
    axs[2].plot(r.col("t_s"), r.col("tau_l_nm"), lw=0.8, label="tau_L")
    axs[2].set(xlabel="t [s]", ylabel="torque [Nm]")
    axs[2].legend(fontsize=8)
    if realtime:
        period_ms = np.diff(r.col("t_s")) * 1e3
        axs[3].hist(period_ms, bins=100, log=True)
        nominal = 1e3 / r.resolved.scenario.control_rate_hz
        axs[3].axvline(nominal, color="k", ls="--", lw=1, label=f"nominal {nominal:g} ms")
        axs[3].set(xlabel="measured period [ms]", ylabel="cycles",
                   title=f"{r.summary.get('overruns', 0)} overruns")
        axs[3].legend(fontsize=8)
    for a in axs:
        a.grid(True, alpha=0.3)
    return _save(fig, out / "overview.png")
