"""When the daemon's checkpoints are written: worth keeping, finite, due; the warm start."""

from __future__ import annotations

import dataclasses
import logging
import math
from pathlib import Path

import numpy as np
import pytest
from test_checkpoint_store import SHAPE, make_weights

from firmware_py.persistence.checkpoint_store import CheckpointStore
from firmware_py.persistence.checkpoint_writer import CheckpointKeeper
from firmware_py.persistence.health import Health, HealthPolicy
from firmware_py.persistence.weights_file import RbfWeights

HEALTHY = Health("RUNNING", 0.01, 1.0, 0, 10.0)


def _healthy_weights(seed: int) -> RbfWeights:
    """A generation recording the health it was taken in (what the warm start accepts)."""
    w = make_weights(seed)
    return dataclasses.replace(w, meta={**w.meta, **HEALTHY.as_meta()})


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _keeper(tmp_path: Path, clock: _Clock, threaded: bool = False) -> CheckpointKeeper:
    return CheckpointKeeper(CheckpointStore(tmp_path / "w", keep=3), HealthPolicy(), 1.0,
                            clock, threaded=threaded, log=logging.getLogger("test.ckpt"))


def test_unhealthy_or_unrecorded_health_is_refused_and_restarts_the_interval(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    clock = _Clock()
    k = _keeper(tmp_path, clock)
    assert math.isnan(k.last_t)
    clock.t = 2.5
    with caplog.at_level("WARNING", logger="test.ckpt"):
        assert not k.worth_keeping(None)
        assert not k.worth_keeping(dataclasses.replace(HEALTHY, rms_err_m=1.0))
    assert k.refused == 2 and k.last_t == 2.5
    assert "not worth keeping" in caplog.text
    assert k.worth_keeping(HEALTHY) and k.refused == 2


def test_non_finite_weights_are_not_saved(tmp_path: Path) -> None:
    clock = _Clock()
    k = _keeper(tmp_path, clock)
    w = make_weights(1)
    bad = np.array(w.weights)
    bad[0, 0] = math.nan
    assert not k.save(dataclasses.replace(w, weights=bad))
    assert k.written == 0 and math.isnan(k.last_t)
    clock.t = 3.0
    assert k.save(w, wait=True)
    assert k.written == 1 and k.last_t == 3.0 and k.last_path is not None
    k.close()


@pytest.mark.parametrize("threaded", [False, True])
def test_saved_generations_warm_start_the_next_run(tmp_path: Path, threaded: bool) -> None:
    clock = _Clock()
    k = _keeper(tmp_path, clock, threaded)
    assert k.load_newest(SHAPE, 0.0) is None and k.warm_start_from is None
    for seed in (1, 2):
        assert k.save(_healthy_weights(seed))
        k.writer.drain()
    k.close()
    assert k.written == 2 and k.writer.errors == 0
    again = _keeper(tmp_path, clock)
    found = again.load_newest(SHAPE, 0.0)
    assert found is not None
    w, path = found
    assert w.update_count == 2 and again.warm_start_from == path.name == k.last_path.name
