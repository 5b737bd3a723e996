"""The overview figure of `rbfbot scenario/sil --plot` (matplotlib, the optional extra)."""

from __future__ import annotations

import dataclasses
import struct
from pathlib import Path

import pytest

pytest.importorskip("matplotlib")

from firmware_py.paper import plots  # noqa: E402
from firmware_py.sim.runner import run_scenario  # noqa: E402
from firmware_py.sim.scenario import load_sim_scenario  # noqa: E402


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("realtime", [False, True])
def test_overview_figure(tmp_path: Path, realtime: bool) -> None:
    res = load_sim_scenario("lemniscate_short")
    res = dataclasses.replace(res, scenario=dataclasses.replace(res.scenario, duration_s=2.0))
    r = run_scenario(res)
    r.summary["realtime"] = realtime  # a real-time run adds the panel of measured periods
    r.summary["overruns"] = 3
    path = plots.scenario_figure(r, tmp_path)
    assert path == tmp_path / "overview.png"
    width, height = _png_size(path)
    assert height == pytest.approx(4 * 110, abs=2)
    assert width == pytest.approx((18 if realtime else 14) * 110, abs=2)


def test_disturbance_figures_mark_the_plant_events(tmp_path: Path) -> None:
    """Figs. 12-13 read the pushes from the plant's side of the scenario."""
    res = load_sim_scenario("sinusoid_push").with_rate(250.0)
    cfg = res.plant.config
    keep = tuple(e for e in cfg.events if e.at_s < 52.0)
    assert keep, "sinusoid_push has a push before 52 s"
    res = dataclasses.replace(
        res, scenario=dataclasses.replace(res.scenario, duration_s=52.0),
        plant=dataclasses.replace(res.plant, config=dataclasses.replace(cfg, duration_s=52.0,
                                                                        events=keep)))
    runs = {"rbf": run_scenario(res), "pd": run_scenario(res, torque="pd")}
    paths = plots.fig12_13_disturbance(runs, tmp_path)
    assert [p.name for p in paths] == ["fig12_disturbance_path.png",
                                       "fig13_disturbance_torques.png"]
    for p in paths:
        assert _png_size(p)[0] > 500
