"""The control daemon's full-rate run log: one row of float64 per control cycle.

The file is one header line ``RBFBOTLOG1 {json}\\n`` (the columns, the rate in Hz, the
names of the supervisor states and the dtype) followed by little-endian float64 rows of
:data:`RUN_LOG_COLUMNS`; the ``state`` column is the index into the header's ``states``.
:class:`RunLog` writes it, :func:`read_run_log` reads it back.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

__all__ = ["RUN_LOG_COLUMNS", "RUN_LOG_MAGIC", "RunLog", "read_run_log"]

RUN_LOG_MAGIC = b"RBFBOTLOG1 "
#: Columns of the full-rate run log, units in the names; ``state`` is the index into the
#: header's ``states``.
RUN_LOG_COLUMNS = ("t_s", "k", "period_s", "x_m", "y_m", "theta_rad", "x_ref_m", "y_ref_m",
                   "v_m_s", "w_rad_s", "vd_m_s", "wd_rad_s", "tau_r_nm", "tau_l_nm",
                   "weight_norm", "state")


class RunLog:
    """Full-rate log: rows go into a preallocated chunk written out when full.

    Args:
        path: the file (its folder is created; an existing file is overwritten).
        rate_hz: the control rate, for the header.
        states: the names of the supervisor states, indexed by the ``state`` column.
        chunk_rows: rows kept in memory between writes.
    """

    def __init__(self, path: Path, rate_hz: float, states: Sequence[str],
                 chunk_rows: int = 512) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        header = {"columns": list(RUN_LOG_COLUMNS), "rate_hz": rate_hz,
                  "states": list(states), "dtype": "<f8"}
        self._fh.write(RUN_LOG_MAGIC + json.dumps(header).encode() + b"\n")
        self._buf = np.zeros((chunk_rows, len(RUN_LOG_COLUMNS)), dtype="<f8")
        self._n = 0
        self.rows = 0

    def add(self, row: tuple[float, ...]) -> None:
        self._buf[self._n] = row
        self._n += 1
        self.rows += 1
        if self._n == self._buf.shape[0]:
            self.flush()

    def flush(self) -> None:
        if self._fh is not None and self._n:
            self._buf[: self._n].tofile(self._fh)
            self._fh.flush()
        self._n = 0

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None


def read_run_log(path: Path | str) -> tuple[dict[str, Any], np.ndarray]:
    """(header, rows) of a run log written by :class:`RunLog`."""
    data = Path(path).read_bytes()
    if not data.startswith(RUN_LOG_MAGIC):
        raise ValueError(f"{path}: not an rbfbot run log")
    end = data.index(b"\n")
    header = json.loads(data[len(RUN_LOG_MAGIC):end])
    body = np.frombuffer(data[end + 1:], dtype="<f8")
    ncol = len(header["columns"])
    rows = body[: (body.size // ncol) * ncol].reshape(-1, ncol)
    return header, rows
