"""The daemon's run log file: rows written in chunks read back bit for bit."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_py.persistence.run_log import RUN_LOG_COLUMNS, RUN_LOG_MAGIC, RunLog, read_run_log

STATES = ("CONNECTING", "RUNNING", "FAULT")


def test_rows_across_chunks_read_back_exactly(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "run.f64"
    log = RunLog(path, 500.0, STATES, chunk_rows=4)
    rows = np.random.default_rng(1).normal(size=(10, len(RUN_LOG_COLUMNS)))
    for row in rows:
        log.add(tuple(row))
    # two chunks of 4 rows on disk, two rows still in memory
    assert log.rows == 10
    header_bytes = path.read_bytes().index(b"\n") + 1
    assert path.stat().st_size - header_bytes == 8 * len(RUN_LOG_COLUMNS) * 8
    log.close()
    header, back = read_run_log(path)
    assert header == {"columns": list(RUN_LOG_COLUMNS), "rate_hz": 500.0,
                      "states": list(STATES), "dtype": "<f8"}
    assert np.array_equal(back, rows)
    log.close()  # a second close does nothing


def test_a_file_without_the_magic_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.f64"
    path.write_bytes(b"RBFBOTLOG0 " + json.dumps({"columns": ["a"]}).encode() + b"\n")
    with pytest.raises(ValueError, match="not an rbfbot run log"):
        read_run_log(path)
    assert RUN_LOG_MAGIC == b"RBFBOTLOG1 "
