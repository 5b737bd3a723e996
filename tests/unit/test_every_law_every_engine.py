"""Every registered law runs on every engine, read from the registry: the single run, the
serial batch and, where the registry says the law has a lanes form, the compiled batch
kernel (robot by robot within 1e-9 of the single runs); a law without one is refused by
the kernel by name."""

from __future__ import annotations

import numpy as np
import pytest
from batch_checks import assert_same_record

from firmware_py.control.registry import KINEMATIC_LAWS, TORQUE_LAWS
from firmware_py.sim import batch_jit
from firmware_py.sim.batch import run_batch, spread
from firmware_py.sim.runner import run_scenario
from firmware_py.sim.scenario import load_sim_scenario
from tools.bench.bench_sim import shortened

PAIRS = [(k, t) for k in KINEMATIC_LAWS for t in TORQUE_LAWS]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("kinematic", "torque"), PAIRS)
def test_the_law_runs_on_every_engine(kinematic: str, torque: str) -> None:
    base = shortened(load_sim_scenario("lemniscate_short"), 0.4)
    robots = [r.with_laws(torque, kinematic) for r in spread(base, 2, seed=4)]
    singles = [run_scenario(r) for r in robots]
    for one in singles:
        assert np.isfinite(one.data).all()
        assert np.abs(one.data[:, [12, 13]]).max() > 0.0  # the law commanded torque
    serial = run_batch(robots, record=True, engine="serial")
    assert serial.data is not None and serial.engine == "serial"
    for i, one in enumerate(singles):
        np.testing.assert_array_equal(serial.data[:, i, :], one.data)
    if not batch_jit.AVAILABLE:
        pytest.skip("numba is not installed: no lanes kernel here")
    lanes = KINEMATIC_LAWS[kinematic].lanes and TORQUE_LAWS[torque].lanes
    if not lanes:
        missing = kinematic if not KINEMATIC_LAWS[kinematic].lanes else torque
        with pytest.raises(batch_jit.KernelUnsupported, match=repr(missing)):
            run_batch(robots, record=True, engine="jit")
        return
    fast = run_batch(robots, record=True, engine="jit")
    assert fast.data is not None and fast.engine == "jit"
    for i, one in enumerate(singles):
        assert_same_record(fast.data[:, i, :], one.data, i)


def test_the_registry_is_what_law_names_lists() -> None:
    from firmware_py.control import law_names

    assert list(KINEMATIC_LAWS) == list(law_names.KINEMATIC)
    assert list(TORQUE_LAWS) == list(law_names.TORQUE)
    for table, names in ((KINEMATIC_LAWS, law_names.KINEMATIC),
                         (TORQUE_LAWS, law_names.TORQUE)):
        for name, entry in table.items():
            assert entry.section == name and entry.summary == names[name]
