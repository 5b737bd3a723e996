"""The simulation bench (tools.bench.bench_sim) runs once, tiny. Benchmarks are
not tests: nothing here is timed; it proves every row runs and the peers' closed loop is the
same as ours (their paths within the bench's tolerance)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from firmware_py.sim import batch_jit
from tools.bench import bench_sim

_MISSING = [m for m in ("scipy", "control") if importlib.util.find_spec(m) is None]


@pytest.mark.skipif(bool(_MISSING), reason=f"the bench extra is not installed (missing: "
                    f"{', '.join(_MISSING)}; pip install 'rbfbot[bench]')")
@pytest.mark.timeout(120)
def test_sim_bench_runs_every_row_and_writes_json(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    assert bench_sim.main(["--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    engines = ["serial", "jit"] if batch_jit.AVAILABLE else ["serial"]
    for row in ("rbfbot runner, single", "scipy solve_ivp RK45", "scipy solve_ivp LSODA",
                "python-control nlsys", *(f"rbfbot batch runner ({e}), N = 1"
                                          for e in engines)):
        assert row in out
    doc = json.loads((tmp_path / "sim.json").read_text())
    rows = {r["what"]: r for r in doc["rows"] if "missing" not in r}
    assert len(rows) == 4 + len(engines)
    assert all(r["within_tolerance"] for r in rows.values()), rows
    assert [(b["robots"], b["engine"]) for b in doc["batch"]] == [
        (n, e) for n in (1, 2) for e in engines]
    assert all(b["robot_s_per_s"] > 0.0 and b["x_bare_loop"] > 0.0 for b in doc["batch"])
    assert bool(doc["jit_compile_s"]) == batch_jit.AVAILABLE


def test_ode_peer_starts_where_the_runner_starts() -> None:
    """The ODE's state at t = 0 is the scenario's start, with X_d' = 0 (the filter primed)."""
    res = bench_sim.shortened(bench_sim.load_sim_scenario("lemniscate"), 0.01)
    ode = bench_sim.ClosedLoopOde(res)
    s0 = ode.initial_state()
    assert tuple(s0[:3]) == res.scenario.start.pose_rad
    assert tuple(s0[3:5]) == res.scenario.start.velocity
    d = ode.rhs(0.0, s0)
    assert d[5] == 0.0 and d[6] == 0.0  # dvd, dwd start at 0, as the discrete filter does
    assert len(d) == s0.size == 7 + 12
