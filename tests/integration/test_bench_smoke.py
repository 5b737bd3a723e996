"""The benchmarks run (once, tiny); their figures are not tests and nothing is timed here."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from firmware_py.core import jit
from tools.bench import bench, bench_daemon


def test_step_bench_prints_every_row(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--quick"]) == 0
    out = capsys.readouterr().out
    for row in ("control step, rbf torque law", "plant step", "CAN decode",
                "daemon cycle, in-process", "sockets open", "telemetry snapshot"):
        assert row in out
    figures = re.findall(r"^\S.*?\s([0-9.]+)\s+([0-9.]+)$", out, flags=re.M)
    # one row more with numba: the plant step with the RK4 kernel's Python function too
    assert len(figures) == (12 if jit.ENABLED else 11)
    assert all(float(us) > 0.0 for us, _ in figures)


@pytest.mark.subprocess
@pytest.mark.realtime
@pytest.mark.timeout(180)
def test_daemon_bench_runs_and_reports_the_end_state(capsys: pytest.CaptureFixture[str],
                                                     tmp_path: Path) -> None:
    assert bench_daemon.main(["--quick", "--seconds", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and "500Hz" in lines[1]
    assert lines[1].split()[-1] in ("RUNNING", "STOPPING", "SAFE_STOP", "FAULT")
