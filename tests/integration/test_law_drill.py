"""The law drill: a new torque law, defined in a test module and registered in one line
(``tests/helpers/drill_law.py``), runs on every engine and they agree.

Each engine runs in a fresh interpreter (``tests/helpers/drill_run.py``: the law is
registered there, never in this process, so no other test sees it): ``rbfbot scenario``,
the daemon's cycle in lockstep on an in-process plant, and ``rbfbot batch --engine
serial``, once compiled with numba and once as Python (``RBFBOT_JIT=0``). The compiled
lanes kernel has no form of the law: ``rbfbot batch`` (jit and auto) and ``rbfbot sweep``
refuse it in one line that names it.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from firmware_py.core import jit
from firmware_py.sim import batch_jit
from firmware_py.sim.runner import COLUMNS

ROOT = Path(__file__).resolve().parents[2]
TOL = 1e-9
TAU = [COLUMNS.index("tau_r_nm"), COLUMNS.index("tau_l_nm")]


def _drill(out: Path, *, compiled: bool) -> Path:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(ROOT / "tests" /
                                                                      "helpers")]),
           "TMPDIR": str(out.parent), "RBFBOT_JIT": "1" if compiled else "0"}
    proc = subprocess.run([sys.executable, "-m", "drill_run", str(out)], cwd=out.parent,
                          env=env, capture_output=True, text=True, timeout=240,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("drill")
    return {"compiled": _drill(base / "compiled", compiled=True),
            "python": _drill(base / "python", compiled=False)}


@pytest.mark.subprocess
@pytest.mark.timeout(600)
@pytest.mark.parametrize("how", ["compiled", "python"])
def test_scenario_and_daemon_run_the_new_law_alike(runs: dict[str, Path], how: str) -> None:
    out = runs[how]
    single = np.load(out / "scenario.npy")
    raw = json.loads((out / "daemon.json").read_text())
    calls, cycles = raw.pop()
    sent = np.array(raw)
    # the daemon armed with 0 Nm, ran the law on every cycle, stopped with 0 Nm
    assert calls == cycles == single.shape[0]
    assert np.all(sent[0] == 0.0) and np.all(sent[-1] == 0.0)
    law = sent[1:-1]
    assert law.shape == (single.shape[0], 2)
    assert np.abs(law).max() > 0.1  # the law really drove the robot
    np.testing.assert_allclose(law, single[:, TAU], rtol=0, atol=TOL)
    # the command's own file holds the same run (to the CSV's 9 digits)
    with open(out / "scenario" / "timeseries.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows, "rbfbot scenario wrote no rows"
    t_csv = np.array([float(r["t_s"]) for r in rows])
    k = np.rint(t_csv / (single[1, 0] - single[0, 0])).astype(int)
    tau_csv = np.array([[float(r["tau_r_nm"]), float(r["tau_l_nm"])] for r in rows])
    np.testing.assert_allclose(tau_csv, single[k][:, TAU], rtol=1e-8, atol=1e-9)


@pytest.mark.subprocess
@pytest.mark.timeout(600)
def test_compiled_and_python_engines_agree(runs: dict[str, Path]) -> None:
    if not jit.ENABLED:
        pytest.skip("numba is not installed: both runs are Python")
    a, b = (np.load(runs[h] / "scenario.npy") for h in ("compiled", "python"))
    np.testing.assert_allclose(a, b, rtol=0, atol=TOL)
    ba, bb = (json.loads((runs[h] / "batch.json").read_text()) for h in ("compiled", "python"))
    assert len(ba) == len(bb) == 3
    for x, y in zip(ba, bb):
        assert x["torque_law"] == y["torque_law"] == "drill_pi"
        for key in ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm"):
            assert x[key] == pytest.approx(y[key], rel=TOL), key
    assert len({round(r["max_pos_err_m"], 9) for r in ba}) == 3  # three different robots


@pytest.mark.subprocess
@pytest.mark.timeout(600)
def test_the_lanes_kernel_refuses_the_new_law_by_name(runs: dict[str, Path]) -> None:
    said = json.loads((runs["compiled"] / "refusals.json").read_text())
    if not batch_jit.AVAILABLE:
        pytest.skip("numba is not installed: auto runs every law robot by robot")
    for what in ("batch_jit", "batch_auto", "sweep"):
        status, err = said[what]
        assert status == 2, (what, err)
        lines = [ln for ln in err.splitlines() if ln]
        assert len(lines) == 1, (what, err)  # one line, before any work
        assert "torque law 'drill_pi' has no lanes kernel" in lines[0], (what, err)
    assert "--engine serial" in said["batch_jit"][1]
