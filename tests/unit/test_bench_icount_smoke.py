"""The callgrind bench's measured work runs for every row (without valgrind: the counting
itself is `make bench`'s; this proves each row's code path works). No timing asserted."""

from __future__ import annotations

import pytest

from tools.bench import bench_icount


@pytest.mark.parametrize("row", bench_icount.ROWS)
def test_every_row_runs(row: str) -> None:
    bench_icount._child(row, 3)


def test_an_unknown_row_is_refused() -> None:
    with pytest.raises(SystemExit):
        bench_icount._child("nope", 1)
