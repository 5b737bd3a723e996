"""`rbfbot paper`: every experiment of the paper's Section VI, one table, one summary.json.

1. Set point from several start poses (Fig. 5-6), positioning PD + RBF.
2. Lemniscate (Fig. 9-11): Kanayama + RBF; the paper's positioning PD + RBF beside it.
3. Sinusoid with two pushes (Fig. 12-13): RBF against the stable dynamic PD baseline.
4. Payload +60 % at mid-run, no retuning (the abstract's claim).
5. Reboot (Fig. 14): a warm start from the first run's saved weights against a cold start.
6. Warm start on the path with a payload.
7. Learnt input gain (beyond the paper): payload +60 % and +100 % (mass and yaw inertia) at
   60 s, the estimate rho_hat against the true ratio, and +100 % with the nominal Bu.
8. One hour of pushes (robust adaptation; the ``push_hour`` scenario).
9. Starts 0.5 m behind and 0.3 m beside the path, heading 60 deg off either way.

Rows 8 and 9 run in a spawned worker process beside the others (:class:`_Background`).
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from firmware_py.persistence import weights_file
from firmware_py.sim.metrics import rms_pos
from firmware_py.sim.runner import RunResult, run_scenario
from firmware_py.sim.scenario import load_sim_scenario


def _first_below(t: np.ndarray, err: np.ndarray, band: float) -> float | None:
    idx = np.nonzero(err < band)[0]
    return float(t[idx[0]]) if idx.size else None


def exp_setpoint() -> tuple[dict[str, Any], list[RunResult]]:
    res = load_sim_scenario("setpoint")
    starts = (res.scenario.start, *res.scenario.alt_starts)
    rows, runs = [], []
    for st in starts:
        r = run_scenario(res.with_start(st))
        t, err = r.col("t_s"), np.hypot(r.col("ex_m"), r.col("ey_m"))
        reach = _first_below(t, err, 0.05)
        # e_theta while approaching: over the last second before entering 5 cm.
        if reach is not None:
            sel = (t > reach - 1.0) & (t < reach)
            eth = float(np.abs(r.col("e_theta_rad")[sel]).max()) if sel.any() else 0.0
        else:
            eth = float("nan")
        rows.append({"start_pose": list(st.pose), "time_to_5cm_s": reach,
                     "final_err_m": r.summary["final_pos_err_m"],
                     "final_abs_e_s_m": float(abs(r.col("e_s_m")[-1])),
                     "max_abs_e_theta_last_s_before_5cm_rad": eth,
                     "peak_torque_nm": r.summary["peak_torque_nm"]})
        runs.append(r)
    return {"runs": rows}, runs


def exp_lemniscate() -> tuple[dict[str, Any], dict[str, RunResult]]:
    res = load_sim_scenario("lemniscate")
    runs = {
        "rbf_kanayama": run_scenario(res, torque="rbf", kinematic="kanayama"),
        "rbf_positioning_pd": run_scenario(res, torque="rbf", kinematic="positioning_pd"),
        "pd_kanayama": run_scenario(res, torque="pd", kinematic="kanayama"),
        "ct_kanayama": run_scenario(res, torque="ct", kinematic="kanayama"),
    }
    return {k: v.summary for k, v in runs.items()}, runs


def exp_disturbance() -> tuple[dict[str, Any], dict[str, RunResult]]:
    res = load_sim_scenario("sinusoid_push")
    runs = {"rbf": run_scenario(res, torque="rbf"), "pd": run_scenario(res, torque="pd"),
            "ct": run_scenario(res, torque="ct")}
    lit = res.controller.pd
    from dataclasses import replace

    literal = replace(res, controller=replace(res.controller, pd=replace(lit, form="literal")))
    runs["pd_literal"] = run_scenario(literal, torque="pd")
    return {k: v.summary for k, v in runs.items()}, runs


def exp_payload() -> tuple[dict[str, Any], dict[str, RunResult]]:
    res = load_sim_scenario("payload")
    runs = {"rbf": run_scenario(res, torque="rbf"), "pd": run_scenario(res, torque="pd")}
    out = {k: v.summary for k, v in runs.items()}
    for v in out.values():
        p = v["payload"]
        p["ratio_after_before"] = p["rms_after_m"] / p["rms_before_m"]
    return out, runs


def _gain_row(r: RunResult) -> dict[str, Any]:
    p = r.summary["payload"]
    return {"rms_before_m": p["rms_before_m"], "rms_after_m": p["rms_after_m"],
            "ratio_after_before": p["rms_after_m"] / p["rms_before_m"],
            "peak_torque_nm": r.summary["peak_torque_nm"],
            "gain_estimate": r.summary.get("gain_estimate")}


def _gain_adapt(res: Any, on: bool) -> Any:
    """``res`` with the RBF law's input gain learnt (``rbf.gain_adapt``, the default) or
    the nominal Bu of eq. (12), the paper's law."""
    from dataclasses import replace

    c = res.controller
    return replace(res, controller=replace(c, rbf=replace(c.rbf, gain_adapt=on)))


def learnt(res: Any) -> Any:
    """``res`` with the input gain learnt (the default controller already does)."""
    return _gain_adapt(res, True)


def nominal_bu(res: Any) -> Any:
    """``res`` with the nominal Bu (``rbf.gain_adapt: false``, as in the paper)."""
    return _gain_adapt(res, False)


def exp_payload_gain(plus100_nominal: RunResult | None = None
                     ) -> tuple[dict[str, Any], dict[str, RunResult]]:
    """Payload +60 % and +100 % of mass and yaw inertia at 60 s with the input gain learnt
    (``rbf.gain_adapt: true``, the default, with the identifier of ``gain_law``), and
    +100 % with the paper's law (the nominal Bu); and the nominal robot on the same
    lemniscate with the gain learnt (its estimate should stay 1)."""
    runs = {"plus60": run_scenario(learnt(load_sim_scenario("payload")), torque="rbf")}
    res = load_sim_scenario("payload100")
    runs["plus100"] = run_scenario(learnt(res), torque="rbf")
    runs["plus100_nominal_bu"] = plus100_nominal or run_scenario(nominal_bu(res), torque="rbf")
    out = {k: _gain_row(v) for k, v in runs.items()}
    runs["nominal"] = r = run_scenario(learnt(load_sim_scenario("lemniscate")), torque="rbf")
    out["nominal"] = {"rms_pos_err_after_settle_m": r.summary["rms_pos_err_after_settle_m"],
                      "peak_torque_nm": r.summary["peak_torque_nm"],
                      "gain_estimate": r.summary.get("gain_estimate")}
    return out, runs


def exp_reboot(folder: Path | None = None) -> tuple[dict[str, Any], dict[str, RunResult]]:
    """Cold run -> save weights -> warm run from the file, on the same scenario."""
    res = load_sim_scenario("lemniscate")
    cold = run_scenario(res, torque="rbf")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(folder or tmp) / "weights.json"
        weights_file.save(path, cold.weights())
        loaded = weights_file.load(path)
    warm = run_scenario(res, torque="rbf", initial_weights=loaded)
    out: dict[str, Any] = {}
    for name, r in (("cold", cold), ("warm", warm)):
        t = r.col("t_s")
        sel = t < 10.0
        out[name] = {"rms_first_10s_m": rms_pos(r.col("ex_m")[sel], r.col("ey_m")[sel]),
                     "rms_whole_run_m": r.summary["rms_pos_err_m"],
                     "rms_vel_err_first_10s_m_s": float(math.sqrt(np.mean(
                         (r.col("vd_m_s")[sel] - r.col("v_m_s")[sel]) ** 2))),
                     "peak_torque_nm": r.summary["peak_torque_nm"]}
    out["weights_loaded_exactly"] = bool(np.array_equal(loaded.weights, cold.stack.rbf.weights
                                                        if cold.stack.rbf else None))
    w, c = out["warm"], out["cold"]
    out["warm_over_cold_first_10s"] = w["rms_first_10s_m"] / c["rms_first_10s_m"]
    out["warm_over_cold_whole"] = w["rms_whole_run_m"] / c["rms_whole_run_m"]
    return out, {"cold": cold, "warm": warm}


def exp_warm_payload() -> tuple[dict[str, Any], dict[str, RunResult]]:
    """Warm start that shows its worth: on the path from t = 0, carrying a payload; a cold
    run of the same robot learns the weights, a warm run starts from them."""
    res = load_sim_scenario("warm_payload")
    cold = run_scenario(res, torque="rbf")
    saved = cold.weights()
    warm = run_scenario(res, torque="rbf", initial_weights=saved)
    out: dict[str, Any] = {}
    #: rho_hat learnt by the cold run, saved with its weights and loaded by the warm one
    #: (None when the law does not learn the input gain)
    carried = weights_file.gain_estimate_of(saved)
    out["gain_estimate_carried"] = None if carried is None else list(carried)
    for name, r in (("cold", cold), ("warm", warm)):
        win = r.summary["windows"][0]
        out[name] = {"rms_first_10s_m": win["rms_pos_err_m"],
                     "rms_vel_err_first_10s_m_s": win["rms_vel_err_m_s"],
                     "rms_angvel_err_first_10s_rad_s": win["rms_angvel_err_rad_s"]}
    out["warm_over_cold_vel_first_10s"] = (out["warm"]["rms_vel_err_first_10s_m_s"]
                                           / out["cold"]["rms_vel_err_first_10s_m_s"])
    out["warm_over_cold_pos_first_10s"] = (out["warm"]["rms_first_10s_m"]
                                           / out["cold"]["rms_first_10s_m"])
    return out, {"cold": cold, "warm": warm}


def between_pushes_rms(r: RunResult) -> list[float]:
    """RMS position error (m) from 5 s after each push to the next push (or the end)."""
    t = r.col("t_s")
    e2 = r.col("ex_m") ** 2 + r.col("ey_m") ** 2
    at = [d["at_s"] for d in r.summary["disturbances"]]
    out = []
    for a, b in zip(at, [*at[1:], t[-1]]):
        sel = (t >= a + 5.0) & (t < b)
        out.append(float(np.sqrt(e2[sel].mean())))
    return out


def push_hour_figures(r: RunResult) -> dict[str, Any]:
    """The bars of the hour of pushes: the weight norm's 10-minute means (it rises at each
    push and decays between them, so means, not samples) from 10 min on, and the peak
    torque and the RMS error between pushes, first five pushes against the last five."""
    t, wn = r.col("t_s"), r.col("weight_norm")
    end = float(r.resolved.scenario.duration_s)
    means = [float(wn[(t >= a) & (t < a + 600.0)].mean())
             for a in np.arange(600.0, end - 599.0, 600.0)]
    peaks = [d["peak_torque_after_nm"] for d in r.summary["disturbances"]]
    rms = between_pushes_rms(r)
    step = max(1, int(round(1.0 / r.resolved.period_s)))  # a 1 Hz trace for the figure
    return {"pushes": len(peaks), "weight_norm_10min_means": means,
            "norm_last_30min_over_10min": max(means[2:]) / means[0] if len(means) > 2
            else None, "final_weight_norm": r.summary["final_weight_norm"],
            "peak_torque_first5_nm": float(np.mean(peaks[:5])),
            "peak_torque_last5_nm": float(np.mean(peaks[-5:])),
            "rms_between_first5_m": float(np.mean(rms[:5])),
            "rms_between_last5_m": float(np.mean(rms[-5:])),
            "trace": {"t_s": t[::step].tolist(), "weight_norm": wn[::step].tolist(),
                      "pos_err_m": np.hypot(r.col("ex_m"), r.col("ey_m"))[::step].tolist()}}


def exp_push_hour(**rbf: Any) -> dict[str, Any]:
    """One hour of pushes (``push_hour``) with the default law, or with ``rbf`` settings
    replaced (e.g. ``sigma=0.0, weight_bound=0.0`` to see the drift)."""
    from dataclasses import replace

    res = load_sim_scenario("push_hour")
    if rbf:
        c = res.controller
        res = replace(res, controller=replace(c, rbf=replace(c.rbf, **rbf)))
    return push_hour_figures(run_scenario(res, torque="rbf"))


def _worker_rows() -> dict[str, Any]:
    """The rows run in the worker process (summaries only: no time series cross over):
    the hour of pushes (~50 s) and the offset starts, beside the rest in the parent."""
    return {"push_hour": exp_push_hour(), "offset_start": exp_offset_start()[0]}


def _push_hour_worker(conn: Any, parent_pid: int) -> None:
    """:func:`_worker_rows` in a worker process: dies with the parent, ignores Ctrl-C (the
    parent handles it and stops the worker), sends ("ok", rows) or ("error", text)."""
    import signal

    from firmware_py.core.processes import tie_to_parent

    tie_to_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        conn.send(("ok", _worker_rows()))
    except Exception as exc:  # reported by the parent, which fails the run with it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
    finally:
        conn.close()


class _Background:
    """:func:`_worker_rows` in a spawned worker process while the parent runs the rest."""

    def __init__(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._recv, send = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_push_hour_worker, args=(send, os.getpid()),
                                 name="rbfbot-paper-push-hour", daemon=True)
        self._proc.start()
        send.close()

    def result(self) -> dict[str, Any]:
        while not self._recv.poll(0.2):
            if not self._proc.is_alive():
                raise RuntimeError(f"the worker of rows 8 and 9 died (exit code "
                                   f"{self._proc.exitcode}) before sending its result")
        kind, value = self._recv.recv()
        if kind != "ok":
            raise RuntimeError(f"rows 8 and 9 failed in their worker: {value}")
        return value

    def stop(self) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
        self._proc.join(5.0)
        self._recv.close()


def exp_offset_start() -> tuple[dict[str, Any], dict[str, RunResult]]:
    """Starts 0.5 m behind and 0.3 m beside the lemniscate's start (500 Hz), heading 60 deg
    off either way, standing, against a start on the path at the reference's speed: RMS
    after settling and the peak torque."""
    from firmware_py.control.references import Reference
    from firmware_py.core.scenario_base import StartSpec

    base = load_sim_scenario("lemniscate").with_rate(500.0)
    s = Reference(base.scenario.reference).sample(0.0)
    th, h = math.degrees(s.heading), s.heading
    x = s.x - 0.5 * math.cos(h) - 0.3 * math.sin(h)
    y = s.y - 0.5 * math.sin(h) + 0.3 * math.cos(h)
    runs = {"on_path": run_scenario(base.with_start(
        StartSpec(pose=(s.x, s.y, th), velocity=(s.speed, 0.0))))}
    for off in (60.0, -60.0):
        runs[f"offset_{off:+.0f}deg"] = run_scenario(base.with_start(
            StartSpec(pose=(x, y, th + off), velocity=(0.0, 0.0))))
    ref = runs["on_path"].summary["rms_pos_err_after_settle_m"]
    out: dict[str, Any] = {}
    for k, r in runs.items():
        rms = r.summary["rms_pos_err_after_settle_m"]
        out[k] = {"rms_pos_err_after_settle_m": rms, "over_on_path": rms / ref,
                  "peak_torque_nm": r.summary["peak_torque_nm"]}
    return out, runs


def _fmt(x: Any, unit: str = "", scale: float = 1.0, nd: int = 2) -> str:
    if x is None:
        return "never"
    if isinstance(x, float) and not math.isfinite(x):
        return "diverged"
    return f"{x * scale:.{nd}f}{unit}"


def results_table(s: dict[str, Any]) -> Table:
    t = Table(title="rbfbot paper: Section VI experiments (measured)", show_lines=False)
    for col in ("experiment", "controller", "figure", "value", "bar"):
        t.add_column(col)
    for i, r in enumerate(s["setpoint"]["runs"]):
        t.add_row("1 set point" if i == 0 else "", f"PD-pos + RBF from {r['start_pose']}",
                  "time to < 5 cm / final error", f"{_fmt(r['time_to_5cm_s'], ' s', nd=1)} / "
                  f"{_fmt(r['final_err_m'], ' mm', 1e3, 1)}", "< 30 s")
    lem = s["lemniscate"]
    for k, label in (("rbf_kanayama", "Kanayama + RBF"), ("rbf_positioning_pd", "PD-pos + RBF"),
                     ("pd_kanayama", "Kanayama + PD"), ("ct_kanayama", "Kanayama + CT (exact)")):
        v = lem[k]
        t.add_row("2 lemniscate" if k == "rbf_kanayama" else "", label,
                  "RMS pos err after 30 s / vel err v, w after 10 s / peak torque",
                  f"{_fmt(v['rms_pos_err_after_settle_m'], ' mm', 1e3, 1)} / "
                  f"{_fmt(v['rms_vel_err_m_s'], '', 1, 4)} m/s, "
                  f"{_fmt(v['rms_angvel_err_rad_s'], '', 1, 4)} rad/s / "
                  f"{_fmt(v['peak_torque_nm'], ' Nm')}",
                  "< 20 mm / < 0.01, < 0.05 / <= 1 Nm" if k == "rbf_kanayama" else "")
    dist = s["disturbance"]
    for k, label in (("rbf", "Kanayama + RBF"), ("pd", "Kanayama + PD (stable)"),
                     ("ct", "Kanayama + CT (exact)"), ("pd_literal", "PD as printed")):
        v = dist[k]
        rec = ", ".join(_fmt(d["recovery_s"], " s", nd=1) for d in v["disturbances"])
        t.add_row("3 pushes" if k == "rbf" else "", label,
                  "RMS pos err / peak torque / recovery to 5 cm",
                  f"{_fmt(v['rms_pos_err_m'], ' mm', 1e3, 1)} / {_fmt(v['peak_torque_nm'], ' Nm')}"
                  f" / {rec}", "RBF <= 0.5 x PD, lower peak, < 10 s" if k == "rbf" else "")
    pay = s["payload"]
    for k in ("rbf", "pd"):
        p = pay[k]["payload"]
        t.add_row("4 payload +60 %" if k == "rbf" else "", k.upper(),
                  "RMS before / after the change (ratio)",
                  f"{_fmt(p['rms_before_m'], ' mm', 1e3, 2)} / "
                  f"{_fmt(p['rms_after_m'], ' mm', 1e3, 2)}"
                  f" ({p['ratio_after_before']:.2f})", "< 2 x" if k == "rbf" else "")
    rb = s["reboot"]
    for k in ("cold", "warm"):
        t.add_row("5 reboot" if k == "cold" else "", f"RBF {k} start",
                  "RMS first 10 s / whole run",
                  f"{_fmt(rb[k]['rms_first_10s_m'], ' mm', 1e3, 1)} / "
                  f"{_fmt(rb[k]['rms_whole_run_m'], ' mm', 1e3, 1)}",
                  "warm <= 1.2 x cold" if k == "warm" else "")
    wp = s.get("warm_payload")
    if wp:
        for k in ("cold", "warm"):
            t.add_row("6 warm start, payload" if k == "cold" else "", f"RBF {k} start",
                      "RMS pos / v error, first 10 s",
                      f"{_fmt(wp[k]['rms_first_10s_m'], ' mm', 1e3, 2)} / "
                      f"{_fmt(wp[k]['rms_vel_err_first_10s_m_s'], ' m/s', 1, 5)}",
                      "warm v err <= 0.8 x cold" if k == "warm" else "")
    pg = s.get("payload_gain")
    if pg:
        for k, label in (("plus60", "RBF, +60 %"), ("plus100", "RBF, +100 %"),
                         ("plus100_nominal_bu", "RBF, +100 %, nominal Bu")):
            v, g = pg[k], pg[k]["gain_estimate"]
            est = (f"; rho v {g['rho_v']:.2f} (true {g['true_rho_v']:.2f}), "
                   f"w {g['rho_w']:.2f} (true {g['true_rho_w']:.2f})"
                   if g and k != "plus100_nominal_bu" else "")
            t.add_row("7 learnt input gain" if k == "plus60" else "", label,
                      "RMS before / after (ratio); estimate at 120 s",
                      f"{_fmt(v['rms_before_m'], ' mm', 1e3, 2)} / "
                      f"{_fmt(v['rms_after_m'], ' mm', 1e3, 2)} "
                      f"({v['ratio_after_before']:.2f}){est}",
                      "< 1.3 x; rho within 10 %" if k != "plus100_nominal_bu" else "")
        nom = pg.get("nominal")
        if nom and nom["gain_estimate"]:
            g = nom["gain_estimate"]
            t.add_row("", "RBF, nominal robot", "RMS after settling; estimate at 120 s",
                      f"{_fmt(nom['rms_pos_err_after_settle_m'], ' mm', 1e3, 2)}; rho v "
                      f"{g['rho_v']:.3f}, w {g['rho_w']:.3f} (true 1)", "rho within 10 %")
    ph = s.get("push_hour")
    if ph:
        t.add_row("8 one hour of pushes", "Kanayama + RBF, 250 Hz",
                  f"|W| 10-min mean at 10 min / last 30 min max; {ph['pushes']} pushes: "
                  "peak torque, RMS between, first 5 / last 5",
                  f"{ph['weight_norm_10min_means'][0]:.2f} / "
                  f"{max(ph['weight_norm_10min_means'][2:]):.2f}; "
                  f"{ph['peak_torque_first5_nm']:.2f} / {ph['peak_torque_last5_nm']:.2f} Nm, "
                  f"{_fmt(ph['rms_between_first5_m'], '', 1e3)} / "
                  f"{_fmt(ph['rms_between_last5_m'], ' mm', 1e3)}", "no growth beyond 10 %")
    off = s.get("offset_start")
    if off:
        for k, v in off.items():
            t.add_row("9 offset starts" if k == "on_path" else "", f"Kanayama + RBF, {k}",
                      "RMS after 30 s (x on-path) / peak torque",
                      f"{_fmt(v['rms_pos_err_after_settle_m'], ' mm', 1e3, 3)} "
                      f"({v['over_on_path']:.2f}) / {_fmt(v['peak_torque_nm'], ' Nm')}",
                      "<= 1.3 x, <= 1 Nm" if k != "on_path" else "")
    return t


def run_paper(out_dir: Path, plot: bool = True, console: Console | None = None) -> dict[str, Any]:
    console = console or Console()
    out_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {}
    runs: dict[str, Any] = {}
    hour = _Background()  # rows 8 (the longest) and 9, on the other core
    try:
        for name, fn in (("setpoint", exp_setpoint), ("lemniscate", exp_lemniscate),
                         ("disturbance", exp_disturbance), ("payload", exp_payload),
                         ("reboot", exp_reboot), ("warm_payload", exp_warm_payload),
                         ("payload_gain", exp_payload_gain)):
            with console.status(f"running {name} ..."):
                summary[name], runs[name] = fn()
            console.log(f"{name} done")
        with console.status("running push_hour and offset_start (in a worker) ..."):
            summary.update(hour.result())
        trace = summary["push_hour"].pop("trace")  # for the figure, not summary.json
        console.log("push_hour and offset_start done")
    finally:
        hour.stop()
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    console.print(results_table(summary))
    if plot:
        try:
            from firmware_py.paper import plots
        except ImportError as exc:  # matplotlib is the optional extra `plot`
            console.print(f"[yellow]no figures: {exc} (pip install 'rbfbot[plot]')[/]")
        else:
            for p in [*plots.paper_figures(runs, out_dir),
                      plots.push_hour_figure(trace, out_dir)]:
                console.print(f"figure: {p}")
    console.print(f"summary: {out_dir / 'summary.json'}")
    return summary
