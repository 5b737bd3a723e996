"""``rbfbot sweep`` on a real Dask cluster: every planned run once, resumable, summarised."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

pytest.importorskip("distributed", reason="the sweep extra (dask[distributed]) is missing")

from firmware_py.core.config import build  # noqa: E402
from firmware_py.sim.scenario import load_sim_scenario  # noqa: E402
from firmware_py.sim.sweep import SweepSpec, plan, run_sweep  # noqa: E402

pytestmark = [pytest.mark.subprocess, pytest.mark.slow, pytest.mark.timeout(240)]


def _spec(tmp_path: Path) -> SweepSpec:
    src = Path(load_sim_scenario("lemniscate_short").source).read_text()
    short = tmp_path / "short.yaml"
    short.write_text(src.replace("duration_s: 20", "duration_s: 2")
                     .replace("windows_s: [[0, 10], [10, 20]]", "windows_s: []")
                     .replace("settle_s: 10", "settle_s: 1").replace("vel_settle_s: 10",
                                                                     "vel_settle_s: 1")
                     .replace("control_rate_hz: 1000", "control_rate_hz: 250"))
    return build(SweepSpec, {
        "name": "tiny", "scenario": str(short), "torque_laws": ["rbf", "pd"],
        "samples": 4, "seed": 3, "chunk": 2,
        "params": [{"name": "mass_scale", "low": 0.8, "high": 3.0},
                   {"name": "push_n", "low": 0.0, "high": 80.0},
                   {"name": "encoder_counts", "values": [1024, 8192]}],
        "bars": {"max_rms_err_after_settle_m": 0.7}}, "<test>")


def test_plan_is_fixed_by_the_seed(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    a, b = plan(spec), plan(spec)
    assert a == b and len(a) == 8 and [r["run"] for r in a] == list(range(8))
    assert {r["law"] for r in a} == {"rbf", "pd"}
    assert all(r["encoder_counts"] in (1024, 8192) for r in a)


def test_interrupted_then_resumed_does_every_run_once(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    out = tmp_path / "out"
    first = run_sweep(spec, out, workers=1, max_chunks=2, progress=False)
    assert first["runs"] == 4 and not first["complete"]
    done = run_sweep(spec, out, workers=1, resume=True, progress=False)
    assert done["complete"] and done["runs"] == 8
    with open(out / "rows.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert sorted(int(r["run"]) for r in rows) == list(range(8))
    summary = json.loads((out / "summary.json").read_text())
    for law in ("rbf", "pd"):
        v = summary["laws"][law]
        assert v["runs"] == 4 and 0.0 <= v["pass_rate"] <= 1.0
    # a run is a real simulation: a heavy robot pushed hard differs from a light one
    errs = {float(r["rms_err_after_settle_m"]) for r in rows}
    assert len(errs) == 8
