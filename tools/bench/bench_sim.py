"""`make bench`, simulation rows: our runner (single and batch) against the same closed loop
in scipy ``solve_ivp`` (RK45, LSODA) and in python-control's nonlinear I/O systems.

The closed loop is Kanayama + RBF on the full plant (mass-centre offset terms). Ours is
discrete at its real rate (1 kHz), with odometry from quantised encoders, torque limits
and the X_d' filter in backward Euler. The peers integrate the same loop written as one
ODE, as a user would write it: the plant of eq. (7)-(10) with the offset terms, the law of
eq. (12) on the true (v, w), the adaptation W' = -F (phi e^T + sigma W) as 12 more states,
the filter s/(tau s + 1) for X_d' as 2 states, the same wheel-speed and torque limits.
What differs is only the sampling (1 kHz zero-order hold against continuous) and the
sensors, so the trajectories must agree within ``TOLERANCE_M`` in position.

Every row is measured in the same process beside a baseline: a bare Python loop of the
same length (one empty call per period), so the ratios compare across machines. The batch
rows run each batch size on both engines of the batch runner: ``serial`` (robot by robot,
each robot's single run) and ``jit`` (the compiled lanes kernel,
:mod:`firmware_py.sim.batch_jit`; a note instead when numba is not installed), after the
kernel's first call (its compilation, or the load of numba's cache, is reported as
``jit_compile_s``).
Prints a table and writes ``out/bench/sim.json``. Needs the ``bench`` extra (scipy,
python-control) for the peer rows; without them those rows say so.

Run: ``python -m tools.bench.bench_sim`` (``--quick``: a 1 s scenario and tiny
batches, to prove it works; the figures then mean nothing).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.control.kanayama import Kanayama
from firmware_py.control.references import Reference, RefSample
from firmware_py.core.dynamics import Dynamics
from firmware_py.core.jsonable import jsonable
from firmware_py.sim import batch_jit
from firmware_py.sim.batch import run_batch, spread
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import SimScenario, load_sim_scenario

__all__ = ["TOLERANCE_M", "ClosedLoopOde", "main", "run_bench"]

#: Largest allowed difference between a peer's axle-centre path and ours, in m, over the
#: whole run (start transient included).
TOLERANCE_M = 1e-3
#: Integrator tolerances of the peers.
RTOL, ATOL = 1e-6, 1e-9


def shortened(res: SimScenario, duration_s: float) -> SimScenario:
    """``res`` run for ``duration_s`` s (both sides of the scenario)."""
    if duration_s == res.scenario.duration_s:
        return res
    return dataclasses.replace(
        res, scenario=dataclasses.replace(res.scenario, duration_s=duration_s),
        plant=dataclasses.replace(res.plant, config=dataclasses.replace(
            res.plant.config, duration_s=duration_s)))


class ClosedLoopOde:
    """Kanayama + RBF + plant as one ODE, ds/dt = f(t, s), in plain floats.

    State (19 + ... floats): x, y, theta (m, rad), v, w (m/s, rad/s), the X_d' filter
    states p_v, p_w (m/s, rad/s), then W row-major (n_units x 2). The law sees the true
    (x, y, theta, v, w): no encoders.
    """

    def __init__(self, res: SimScenario) -> None:
        c = res.controller
        if c.kinematic != "kanayama" or c.torque != "rbf":
            raise ValueError("the ODE peer is written for Kanayama + RBF")
        self.res = res
        self.ref = Reference(res.scenario.reference)
        self.rs = RefSample()
        self.kin = Kanayama(c.kanayama)
        self.dyn = Dynamics(res.true_robot, res.plant.config.plant.offset_terms)
        rbf = c.rbf
        self.units = [(float(a), float(b)) for a, b in rbf.centres]
        self.iv, self.iw = 1.0 / rbf.widths[0], 1.0 / rbf.widths[1]
        self.k0, self.k1 = rbf.gain_k
        bi = np.linalg.inv(np.array(res.nominal.bu, dtype=float))
        self.bi = tuple(float(x) for x in bi.ravel())
        self.gain = (1.0 if rbf.paper_sign else -1.0) * rbf.learning_rate
        #: sigma-modification: W' = -F (phi e^T + sigma W) (the projection bound is never
        #: reached in these runs; the runner reports it if it were)
        self.leak = rbf.learning_rate * rbf.sigma
        self.tau = c.xd_dot_tau_s
        self.torque_lim = c.limits.torque_nm or res.nominal.torque_limit_nm
        self.plant_lim = res.true_robot.torque_limit_nm
        self.wheel_lim = c.limits.wheel_speed_rad_s
        self.r, self.big_r = res.nominal.wheel_radius_m, res.nominal.half_track_m
        self.calls = 0

    def desired(self, t: float, x: float, y: float, th: float) -> tuple[float, float]:
        """(v_d, w_d) of Kanayama's law, scaled to the wheel-speed limit."""
        vd, wd = self.kin.update(x, y, th, self.ref.sample(t, self.rs), 0.0)
        wmax = max(abs(vd + self.big_r * wd), abs(vd - self.big_r * wd)) / self.r
        if wmax > self.wheel_lim:
            k = self.wheel_lim / wmax
            vd, wd = vd * k, wd * k
        return vd, wd

    def initial_state(self) -> np.ndarray:
        sc = self.res.scenario
        x, y, th = sc.start.pose_rad
        v, w = sc.start.velocity
        vd, wd = self.desired(0.0, x, y, th)  # the filter starts primed: X_d' = 0
        w0 = self.res.controller.rbf.initial_weight
        return np.array([x, y, th, v, w, vd, wd] + [w0] * (2 * len(self.units)))

    def rhs(self, t: float, s: Any) -> list[float]:
        """ds/dt at time t (s); eq. (7)-(10), (12), (20)."""
        self.calls += 1
        x, y, th, v, w, pv, pw = (float(a) for a in s[:7])
        vd, wd = self.desired(t, x, y, th)
        dvd, dwd = (vd - pv) / self.tau, (wd - pw) / self.tau  # s/(tau s + 1)
        ev, ew = vd - v, wd - w
        f0 = f1 = 0.0
        dW: list[float] = []
        g, leak = self.gain, self.leak
        for i, (cv, cw) in enumerate(self.units):
            zv, zw = (v - cv) * self.iv, (w - cw) * self.iw
            p = math.exp((zv * zv + zw * zw) * -0.5)
            w0, w1 = float(s[7 + 2 * i]), float(s[8 + 2 * i])
            f0 += p * w0
            f1 += p * w1
            dW += (g * p * ev - leak * w0, g * p * ew - leak * w1)
        a0 = -f0 + dvd + self.k0 * ev
        a1 = -f1 + dwd + self.k1 * ew
        b00, b01, b10, b11 = self.bi
        lim, plim = self.torque_lim, self.plant_lim  # the guard's, then the motors'
        tr = min(max(b00 * a0 + b01 * a1, -lim), lim)
        tl = min(max(b10 * a0 + b11 * a1, -lim), lim)
        tr, tl = min(max(tr, -plim), plim), min(max(tl, -plim), plim)
        dv, dw = self.dyn.body_accel(v, w, tr, tl)
        return [v * math.cos(th), v * math.sin(th), w, dv, dw, dvd, dwd, *dW]


def _bare_loop_s(n: int, repeat: int = 5) -> float:
    """Wall time of ``n`` empty calls in a Python loop, best of ``repeat``: the baseline
    of every row."""
    def f(a: float, b: float) -> None:
        return None

    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            f(0.0, 0.0)
        best = min(best, time.perf_counter() - t0)
    return best


def _path_diff(t_ref: np.ndarray, xy_ref: np.ndarray, t: np.ndarray, xy: np.ndarray
               ) -> float:
    """Largest distance, m, between a peer's path (at its times ``t``, which are some of
    ours) and ours."""
    xi = np.interp(t, t_ref, xy_ref[0])
    yi = np.interp(t, t_ref, xy_ref[1])
    return float(np.max(np.hypot(xi - xy[0], yi - xy[1])))


def _peer(name: str, solve: Callable[[], tuple[np.ndarray, np.ndarray, int]],
          sim_s: float, base_s: float, t_ref: np.ndarray, xy_ref: np.ndarray,
          settle_s: float, ref_xy: Callable[[np.ndarray], np.ndarray]) -> dict[str, Any]:
    t0 = time.perf_counter()
    t, xy, calls = solve()
    wall = time.perf_counter() - t0
    diff = _path_diff(t_ref, xy_ref, t, xy)
    after = t >= settle_s
    exy = ref_xy(t) - xy
    rms = float(np.sqrt(np.mean(np.sum(exy[:, after] ** 2, axis=0)))) if after.any() else None
    return {"what": name, "wall_s": wall, "x_real_time": sim_s / wall,
            "x_bare_loop": wall / base_s, "rhs_calls": calls, "max_path_diff_m": diff,
            "within_tolerance": diff <= TOLERANCE_M, "rms_pos_err_after_settle_m": rms}


def run_bench(duration_s: float | None = None, batch_sizes: tuple[int, ...] = (1, 10, 100, 1000),
              batch_duration_s: float = 10.0, peers: bool = True) -> dict[str, Any]:
    """All simulation rows (see the module doc); returns the JSON document."""
    res = load_sim_scenario("lemniscate")
    if duration_s is not None:
        res = shortened(res, duration_s)
    sc = res.scenario
    sim_s, dt = sc.duration_s, res.period_s
    n_steps = int(round(sim_s / dt))
    base_s = _bare_loop_s(n_steps)
    rows: list[dict[str, Any]] = []
    # ours, single
    t0 = time.perf_counter()
    single = run_scenario(res)
    wall = time.perf_counter() - t0
    t_ref = single.col("t_s")
    xy_ref = np.array([single.col("x_true_m"), single.col("y_true_m")])
    rows.append({"what": "rbfbot runner, single (1 kHz, RK4 x2, encoders)", "wall_s": wall,
                 "x_real_time": sim_s / wall, "x_bare_loop": wall / base_s,
                 "max_path_diff_m": 0.0, "within_tolerance": True,
                 "rms_pos_err_after_settle_m": single.summary["rms_pos_err_after_settle_m"]})
    if peers:
        rows += _peer_rows(res, sim_s, base_s, t_ref, xy_ref)
    # ours, batch of one (recording every column) against the single run's first part
    bres = shortened(res, min(batch_duration_s, sim_s))
    b_sim = bres.scenario.duration_s
    k = int(round(b_sim / dt))
    engines = ("serial", "jit") if batch_jit.AVAILABLE else ("serial",)
    compile_s: dict[str, float] = {}
    if batch_jit.AVAILABLE:  # the first calls: compile, or load numba's cache
        compile_s = {"serial": batch_jit.compile_kernel(parallel=False),
                     "parallel": batch_jit.compile_kernel(parallel=True)}
    for engine in engines:
        one = run_batch([bres], record=True, engine=engine)
        bdiff = float(np.max(np.abs(one.data[:, 0, :] - single.data[:k])))
        rows.append({"what": f"rbfbot batch runner ({engine}), N = 1, first {b_sim:g} s, "
                             f"recorded",
                     "wall_s": one.wall_s, "x_real_time": b_sim / one.wall_s,
                     "x_bare_loop": one.wall_s / _bare_loop_s(k), "max_path_diff_m": bdiff,
                     "within_tolerance": bdiff <= 1e-9, "rms_pos_err_after_settle_m": None})
    if not batch_jit.AVAILABLE:
        rows.append({"what": "rbfbot batch runner (jit)",
                     "missing": f"numba: {batch_jit.INSTALL}"})
    # batch throughput, both engines, each size beside its own baseline
    batch_rows = []
    for n in batch_sizes:
        robots = spread(bres, n)
        for engine in engines:
            b = run_batch(robots, engine=engine)
            batch_rows.append({"robots": n, "engine": b.engine, "sim_s_each": b_sim,
                               "wall_s": b.wall_s, "robot_s_per_s": b.robot_seconds_per_s,
                               "x_bare_loop": b.wall_s / _bare_loop_s(k)})
    return {"scenario": sc.name, "duration_s": sim_s, "control_rate_hz": sc.control_rate_hz,
            "bare_loop_s": base_s, "tolerance_m": TOLERANCE_M, "rtol": RTOL, "atol": ATOL,
            "machine": {"python": platform.python_version(), "system": platform.platform(),
                        "processor": platform.processor() or platform.machine()},
            "rows": rows, "batch": batch_rows, "jit_compile_s": compile_s,
            "jit_threads": batch_jit.numba.get_num_threads() if batch_jit.AVAILABLE else 0}


def _peer_rows(res: SimScenario, sim_s: float, base_s: float, t_ref: np.ndarray,
               xy_ref: np.ndarray) -> list[dict[str, Any]]:
    """solve_ivp RK45 and LSODA, python-control's nlsys; a note if one is not installed."""
    settle = res.scenario.metrics.settle_s
    ref = Reference(res.scenario.reference)

    def ref_xy(t: np.ndarray) -> np.ndarray:
        pts = [ref.sample(float(x)) for x in t]
        return np.array([[p.x for p in pts], [p.y for p in pts]])

    t_eval = t_ref[::10]
    rows: list[dict[str, Any]] = []
    try:
        from scipy.integrate import solve_ivp
    except ImportError:
        rows.append({"what": "scipy solve_ivp", "missing": "pip install 'rbfbot[bench]'"})
    else:
        for method in ("RK45", "LSODA"):
            ode = ClosedLoopOde(res)

            def solve(ode: ClosedLoopOde = ode, method: str = method
                      ) -> tuple[np.ndarray, np.ndarray, int]:
                sol = solve_ivp(ode.rhs, (0.0, float(t_ref[-1])), ode.initial_state(),
                                method=method, t_eval=t_eval, rtol=RTOL, atol=ATOL)
                if not sol.success:
                    raise RuntimeError(f"solve_ivp {method}: {sol.message}")
                return sol.t, sol.y[:2], ode.calls

            rows.append(_peer(f"scipy solve_ivp {method} (continuous ODE)", solve, sim_s,
                              base_s, t_ref, xy_ref, settle, ref_xy))
    try:
        import control as ct
    except ImportError:
        rows.append({"what": "python-control nlsys", "missing": "pip install 'rbfbot[bench]'"})
    else:
        ode = ClosedLoopOde(res)
        n_states = ode.initial_state().size

        def solve_ct(ode: ClosedLoopOde = ode) -> tuple[np.ndarray, np.ndarray, int]:
            sys = ct.nlsys(lambda t, x, u, params: ode.rhs(t, x), None, inputs=0,
                           states=n_states, outputs=n_states, name="rbfbot_closed_loop")
            resp = ct.input_output_response(
                sys, t_eval, 0.0, ode.initial_state(),
                solve_ivp_method="RK45", solve_ivp_kwargs={"rtol": RTOL, "atol": ATOL})
            return np.asarray(resp.time), np.asarray(resp.states)[:2], ode.calls

        rows.append(_peer("python-control nlsys + input_output_response (RK45)", solve_ct,
                          sim_s, base_s, t_ref, xy_ref, settle, ref_xy))
    return rows


def print_table(doc: dict[str, Any]) -> None:
    print(f"simulation: {doc['scenario']}, {doc['duration_s']:g} s at "
          f"{doc['control_rate_hz']:g} Hz; baseline (bare Python loop, one empty call per "
          f"period): {doc['bare_loop_s'] * 1e3:.1f} ms")
    print(f"{'what':56s} {'wall s':>8s} {'x real':>8s} {'x bare':>7s} {'path diff':>10s} "
          f"{'RMS>settle':>10s}")
    for r in doc["rows"]:
        if "missing" in r:
            print(f"{r['what']:56s} not installed: {r['missing']}")
            continue
        ok = "" if r["within_tolerance"] else " (over tolerance)"
        rms = r["rms_pos_err_after_settle_m"]
        rms_s = "       -  " if rms is None or math.isnan(rms) else f"{rms * 1e3:8.3f}mm"
        print(f"{r['what']:56s} {r['wall_s']:8.3f} {r['x_real_time']:8.1f} "
              f"{r['x_bare_loop']:7.1f} {r['max_path_diff_m'] * 1e3:8.3f}mm {rms_s}{ok}")
    print(f"path diff: largest distance from our single run's true path (tolerance "
          f"{doc['tolerance_m'] * 1e3:g} mm; the batch row: largest difference in any column)")
    if doc["jit_compile_s"]:
        print("jit kernel, first call (compile or cache load): " + ", ".join(
            f"{k} {v:.2f} s" for k, v in doc["jit_compile_s"].items())
            + f"; {doc['jit_threads']} threads")
    print(f"{'batch robots':>12s} {'engine':>6s} {'sim s each':>10s} {'wall s':>8s} "
          f"{'robot-s/s':>10s} {'x bare':>7s}")
    for b in doc["batch"]:
        print(f"{b['robots']:12d} {b['engine']:>6s} {b['sim_s_each']:10g} {b['wall_s']:8.3f} "
              f"{b['robot_s_per_s']:10.4g} {b['x_bare_loop']:7.1f}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench.bench_sim")
    p.add_argument("--quick", action="store_true",
                   help="1 s scenario, batches of 1 and 2: proves it runs, measures nothing")
    p.add_argument("--out", type=Path, default=None,
                   help="folder for sim.json (default out/bench; --quick: none)")
    a = p.parse_args(argv)
    if a.quick:
        doc = run_bench(duration_s=1.0, batch_sizes=(1, 2), batch_duration_s=0.2)
    else:
        doc = run_bench()
    print_table(doc)
    out = a.out if a.out is not None else (None if a.quick else Path("out/bench"))
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "sim.json").write_text(json.dumps(jsonable(doc), indent=2, allow_nan=False)
                                      + "\n")
        print(f"wrote {out / 'sim.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
