"""A CAN log of a SIL run (python-can's own ``can.Logger``, ASC and candump formats) reads
back with ``can.LogReader`` and decodes with our DBC to exactly what the controller used.

The run is a 2 s lemniscate in lockstep over the cross-process virtual CAN bus. The log is
stamped with the loop clock (``k * dt``), so every frame belongs to one control cycle:

* the last Get_Encoder_Estimates per node received in cycle k, decoded by cantools, gives
  the body velocity the controller saw in cycle k (column ``v_m_s`` / ``w_rad_s``);
* the first Set_Input_Torque per node sent in cycle k is the cycle's torque, float32-rounded,
  times the node's direction sign (columns ``tau_r_nm`` / ``tau_l_nm``);
* one SYNC (0x080) per cycle, with the cycle number as its sequence.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest
import yaml

from firmware_py.core.config import resolve
from firmware_py.core.robot import body_from_wheels
from firmware_py.sil.harness import run_sil
from firmware_py.sim.scenario import load_sim_scenario
from hal.bus_config import load_bus

OUR_DBC = Path(__file__).resolve().parents[2] / "hal" / "odrive" / "dbc" / "rbfbot_odrive.dbc"
SYNC_ID = 0x080


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


@pytest.fixture(scope="module")
def short_scenario(tmp_path_factory: pytest.TempPathFactory) -> Path:
    doc = yaml.safe_load(resolve("lemniscate_short", "scenario").read_text())
    doc.update(name="lemniscate_2s", duration_s=2)
    doc["metrics"] = {"settle_s": 1, "vel_settle_s": 1, "windows_s": [[0, 2]]}
    path = tmp_path_factory.mktemp("scenario") / "lemniscate_2s.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


@pytest.mark.parametrize("suffix", [".asc", ".log"])
def test_sil_can_log_decodes_with_our_dbc(short_scenario: Path, tmp_path: Path,
                                          suffix: str) -> None:
    bus_path = str(resolve("can_remote", "bus"))
    bus = load_bus(bus_path)
    res = load_sim_scenario(str(short_scenario))
    log_path = tmp_path / f"sil{suffix}"
    r = run_sil(res, str(short_scenario), bus, bus_path, can_log=log_path)
    dt = res.period_s
    n = r.data.shape[0]
    assert n == round(res.scenario.duration_s / dt)

    db: Any = cantools.database.load_file(OUR_DBC)
    logged = list(can.LogReader(str(log_path)))
    assert len(logged) > 4 * n  # 2 torques + SYNC out, 2 estimates in, per cycle

    enc: dict[tuple[int, int], tuple[float, float]] = {}  # (cycle, node) -> last estimate
    tau: dict[tuple[int, int], float] = {}  # (cycle, node) -> first torque
    syncs: list[tuple[int, int]] = []
    for m in logged:
        k = round(m.timestamp / dt)
        assert m.timestamp == pytest.approx(k * dt, abs=2e-6)  # the loop clock
        if m.arbitration_id == SYNC_ID:
            syncs.append((k, db.decode_message(SYNC_ID, m.data)["Sync_Seq"]))
            continue
        node, cmd = m.arbitration_id >> 5, m.arbitration_id & 0x1F
        if m.is_remote_frame:
            continue  # a request (cycle 0 asks for the first estimates): no payload
        sig = db.decode_message(cmd, m.data)  # every frame decodes (DBC lists node 0 IDs)
        if cmd == 0x09:
            assert m.is_rx
            enc[(k, node)] = (sig["Pos_Estimate"], sig["Vel_Estimate"])
        elif cmd == 0x0E:
            assert not m.is_rx
            tau.setdefault((k, node), sig["Input_Torque"])

    assert syncs == [(k, k) for k in range(n)]
    sign = bus.directions
    nom = res.nominal
    for k in range(n):
        vr = sign[0] * enc[(k, bus.node_ids[0])][1] * 2 * math.pi
        vl = sign[1] * enc[(k, bus.node_ids[1])][1] * 2 * math.pi
        v, w = body_from_wheels(vr, vl, nom.wheel_radius_m, nom.track_width_m)
        assert v == pytest.approx(r.col("v_m_s")[k], rel=1e-9, abs=1e-12), k
        assert w == pytest.approx(r.col("w_rad_s")[k], rel=1e-9, abs=1e-12), k
        assert tau[(k, bus.node_ids[0])] == f32(sign[0] * r.col("tau_r_nm")[k]), k
        assert tau[(k, bus.node_ids[1])] == f32(sign[1] * r.col("tau_l_nm")[k]), k
    # the torques are not all zero: the controller really drove the plant
    assert np.max(np.abs(r.col("tau_r_nm"))) > 0.05


#: What this module needs (see the markers in pyproject.toml).
pytestmark = [pytest.mark.subprocess]
