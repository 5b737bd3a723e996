"""What the commands print about a run: the summary table, and the overview figure."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING

from rich.table import Table

if TYPE_CHECKING:
    from firmware_py.sim.runner import RunResult

__all__ = ["check_plot", "run_label", "scenario_table", "write_overview"]


def run_label(summary: dict, bus: str | None = None) -> str:
    """The name of a run's output folder: its laws and, over a bus, the transport, the
    timing and whether it was logged, so that different runs never overwrite each other."""
    parts = [str(summary.get("kinematic_law", "?")), str(summary.get("torque_law", "?"))]
    if bus is not None:
        parts += [bus, "realtime" if summary.get("realtime") else "lockstep"]
        if summary.get("can_log"):
            parts.append("logged")
    return "-".join(parts)


def check_plot() -> None:
    """Fail before the run when the plot extra is missing (raises UsageError)."""
    from firmware_py.cli.errors import require_module

    require_module("matplotlib", "plotting", "pip install 'rbfbot[plot]' (or --no-plot)")


def scenario_table(summary: dict) -> Table:
    t = Table(title=f"{summary['scenario']}: {summary['kinematic_law']} + {summary['torque_law']}")
    t.add_column("figure")
    t.add_column("value", justify="right")
    rows = [
        ("RMS position error, whole run", summary["rms_pos_err_m"] * 1e3, "mm"),
        (f"RMS position error after {summary['settle_s']:g} s",
         summary["rms_pos_err_after_settle_m"] * 1e3, "mm"),
        ("max position error", summary["max_pos_err_m"] * 1e3, "mm"),
        ("final position error", summary["final_pos_err_m"] * 1e3, "mm"),
        (f"RMS v error after {summary['vel_settle_s']:g} s", summary["rms_vel_err_m_s"], "m/s"),
        (f"RMS w error after {summary['vel_settle_s']:g} s", summary["rms_angvel_err_rad_s"],
         "rad/s"),
        ("peak |torque|", summary["peak_torque_nm"], "Nm"),
        ("RMS torque", summary["rms_torque_nm"], "Nm"),
        ("control step cost (whole loop incl. plant)", summary["step_cost_us"], "us"),
    ]
    for name, v, unit in rows:
        t.add_row(name, f"{v:.4g} {unit}")
    for w in summary.get("windows", []):
        t.add_row(f"RMS position error [{w['t0_s']:g}, {w['t1_s']:g}) s",
                  f"{w['rms_pos_err_m'] * 1e3:.4g} mm")
    for d in summary.get("disturbances", []):
        rec = d["recovery_s"]
        t.add_row(f"{d['kind']} at {d['at_s']:g} s: recovery to band / peak error",
                  f"{'never' if rec is None else f'{rec:.2f} s'} / "
                  f"{d['peak_err_after_m'] * 1e3:.1f} mm")
    for p in summary.get("payloads", [summary["payload"]] if "payload" in summary else []):
        t.add_row(f"payload at {p['at_s']:g} s: RMS before / after",
                  f"{p['rms_before_m'] * 1e3:.3g} / {p['rms_after_m'] * 1e3:.3g} mm")
    drift = summary.get("odometry_drift_final_m")
    if drift is not None and drift > 0.03:  # the odometry is off: say the true figure too
        t.add_row(f"TRUE RMS position error after {summary['settle_s']:g} s",
                  f"{summary['rms_pos_err_true_after_settle_m'] * 1e3:.4g} mm")
        t.add_row("odometry drift at the end", f"{drift * 1e3:.4g} mm")
    if "transport" in summary:  # a run over a bus against the SIL target
        t.add_row("transport", f"{summary['transport']}, "
                  + ("real time" if summary.get("realtime") else "lockstep"))
        t.add_row("overruns", str(summary.get("overruns", 0)))
        per = summary.get("period_ms")
        if per:
            t.add_row("period", f"mean {per['mean']:.3f} ms, std {per['std']:.3f}, "
                                f"p99 {per['p99']:.3f}, max {per['max']:.3f}")
        ds = summary.get("drive_stats") or {}
        t.add_row("bus frames", "  ".join(f"{k} {v}" for k, v in ds.items()))
        lf = summary.get("link_faults")
        if lf:
            t.add_row("link faults", "  ".join(f"{k} {v}" for k, v in lf.items() if v))
    return t


def write_overview(r: RunResult, out: Path) -> None:
    """``--plot``: the overview figure of a run (matplotlib is an optional extra)."""
    try:
        from firmware_py.paper import plots
    except ImportError as exc:
        print(f"no plot: {exc} (pip install 'rbfbot[plot]')", file=sys.stderr)
    else:
        print(f"figure: {plots.scenario_figure(r, out)}")
