"""Checks shared by the batch runner's tests (the compiled and serial engines): robot i of a
batch against ``run_scenario`` on robot i's scenario."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import pytest

from firmware_py.sim.batch import BatchResult
from firmware_py.sim.runner import COLUMNS, run_scenario
from firmware_py.sim.scenario import SimScenario

#: Agreement asked of a batch against the single runs, in every column.
TOL = 1e-9
#: The streamed and recorded summary figures compared.
SUMMARY_KEYS = ("rms_pos_err_after_settle_m", "max_pos_err_m", "peak_torque_nm",
                "rms_vel_err_m_s", "final_weight_norm")


def settle_at(res: SimScenario, settle_s: float) -> SimScenario:
    """``res`` with both settle times at ``settle_s`` (short test runs)."""
    m = dataclasses.replace(res.scenario.metrics, settle_s=settle_s, vel_settle_s=settle_s)
    return dataclasses.replace(res, scenario=dataclasses.replace(res.scenario, metrics=m))


def assert_same_record(batch_data: np.ndarray, single_data: np.ndarray, i: int) -> None:
    """Every column of robot ``i``'s record within TOL of the single run's, no NaN."""
    diff = np.abs(batch_data - single_data)
    assert not np.isnan(diff).any()
    worst = np.unravel_index(np.argmax(diff), diff.shape)
    assert diff.max() <= TOL, (i, COLUMNS[worst[1]], int(worst[0]), float(diff.max()))


def assert_matches_single_runs(batch: BatchResult, robots: Sequence[SimScenario]) -> None:
    """Each robot of a recorded RBF batch against its single run: the record, the summary
    figures, W, the update count and the input-gain estimate rho_hat."""
    assert batch.data is not None
    for i, sc in enumerate(robots):
        single = run_scenario(sc)
        assert_same_record(batch.data[:, i, :], single.data, i)
        for key in SUMMARY_KEYS:
            assert batch.summaries[i][key] == pytest.approx(single.summary[key], rel=1e-9,
                                                            abs=1e-12), (i, key)
        rbf = single.stack.rbf
        assert rbf is not None
        np.testing.assert_allclose(batch.weights[i], rbf.weights, rtol=0, atol=TOL)
        assert batch.update_count[i] == rbf.update_count
        np.testing.assert_allclose(batch.gain_estimate[i], rbf.gain_estimate,
                                   rtol=0, atol=TOL, err_msg=f"robot {i}")
