"""The fault-injecting link: its decisions, both relays, and the short fault campaign."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from firmware_py.core.config import resolve
from firmware_py.sil import fault_campaign
from firmware_py.sil.fault_link import LinkFaults, config_from
from firmware_py.sil.harness import run_sil
from firmware_py.sim.scenario import load_sim_scenario
from hal.bus_config import load_bus

FRAME = bytes(range(8))


def faults(*rules: dict, seed: int = 5) -> LinkFaults:
    return LinkFaults(config_from({"seed": seed, "rules": list(rules)}))


def test_each_kind_does_what_it_says() -> None:
    assert faults({"kind": "drop", "rate": 1.0}).decide(FRAME, "to_host", 0.0) == []
    assert faults({"kind": "drop", "rate": 1.0, "direction": "to_target"}).decide(
        FRAME, "to_host", 0.0) == [(0.0, FRAME, False)]
    dup = faults({"kind": "duplicate", "rate": 1.0}).decide(FRAME, "to_host", 0.0)
    assert dup == [(0.0, FRAME, False)] * 2
    ((_, bad, _),) = faults({"kind": "corrupt", "rate": 1.0}).decide(FRAME, "to_host", 0.0)
    diff = [a ^ b for a, b in zip(bad, FRAME) if a != b]
    assert len(diff) == 1 and bin(diff[0]).count("1") == 1  # exactly one bit flipped
    ((_, cut, _),) = faults({"kind": "truncate", "rate": 1.0}).decide(FRAME, "to_host", 0.0)
    assert 1 <= len(cut) < len(FRAME) and FRAME.startswith(cut)
    inj = faults({"kind": "inject", "rate": 1.0}).decide(FRAME, "to_host", 0.0)
    assert len(inj) == 2 and inj[1][2] is True
    ((delay, _, _),) = faults({"kind": "delay", "rate": 1.0, "delay_s": 0.003}).decide(
        FRAME, "to_host", 0.0)
    assert delay == pytest.approx(0.003)
    gap = faults({"kind": "cut", "start_s": 1.0, "duration_s": 0.5})
    assert [bool(gap.decide(FRAME, "to_host", t)) for t in (0.9, 1.0, 1.49, 1.5)] == [
        True, False, False, True]
    assert gap.stats.counts["cut"] == 2 and gap.stats.passed == 2


def test_one_seed_one_outcome() -> None:
    rule = {"kind": "drop", "rate": 0.3}
    a, b, c = faults(rule, seed=11), faults(rule, seed=11), faults(rule, seed=12)
    seq_a, seq_b, seq_c = ([bool(x.decide(FRAME, "to_host", 0.0)) for _ in range(200)]
                           for x in (a, b, c))
    assert seq_a == seq_b and seq_a != seq_c and 30 < seq_a.count(False) < 90


@pytest.mark.subprocess
@pytest.mark.parametrize("transport", ["can", "serial"])
def test_relays_pass_traffic_unchanged_without_faults(tmp_path: Path, transport: str) -> None:
    """With an empty schedule the link is transparent: the same numbers as without it."""
    src = Path(load_sim_scenario("lemniscate_short").source).read_text()
    short = tmp_path / "s.yaml"
    short.write_text(src.replace("duration_s: 20", "duration_s: 2")
                     .replace("windows_s: [[0, 10], [10, 20]]", "windows_s: []")
                     .replace("settle_s: 10", "settle_s: 1").replace("vel_settle_s: 10",
                                                                     "vel_settle_s: 1"))
    name = "can_remote" if transport == "can" else "serial_pty"
    bus_path = str(resolve(name, "bus"))
    res = load_sim_scenario(str(short))
    plain = run_sil(res, str(short), load_bus(bus_path), bus_path)
    linked = run_sil(res, str(short), load_bus(bus_path), bus_path,
                     link_faults=config_from({"seed": 0, "rules": []}))
    assert linked.summary["link_faults"]["passed"] > 1000
    for key in ("rms_pos_err_m", "peak_torque_nm"):
        assert linked.summary[key] == pytest.approx(plain.summary[key], rel=1e-9), key


@pytest.mark.subprocess
@pytest.mark.slow
@pytest.mark.timeout(240)
def test_short_campaign_never_puts_garbage_on_the_wire(tmp_path: Path) -> None:
    assert fault_campaign.main(["--quick", "--seconds", "2", "--out", str(tmp_path)]) == 0
    clean, faulty = json.loads((tmp_path / "campaign.json").read_text())["link"]
    assert clean["faults"] == 0 and clean["state"] == "RUNNING"
    assert clean["link"]["corrupt"] == 0 and faulty["link"]["corrupt"] > 0
    assert faulty["faults"] >= 1 and faulty["state"] == "SAFE_STOP"
    for row in (clean, faulty):
        assert row["torque_frames"] > 500 and row["bad_torque_frames"] == 0
        assert row["max_abs_torque_nm"] <= 2.0
