"""tracemalloc probe of the hot path: what a step keeps and what it takes at its peak.

tracemalloc sees every block Python takes from the allocator; the floats and small tuples
of a step come from CPython's free lists and do not show. Shared by the tests that check
that a step allocates nothing per cycle (issue 12, item 1).
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable

#: Peak above an empty loop's, in bytes: a few floats (24 B each) beyond the free lists.
PEAK_BUDGET_B = 256


def traced(fn: Callable[[], object], n: int = 5000) -> tuple[int, int]:
    """(net bytes, peak bytes above the start) over ``n`` calls after a warm-up.

    The warm-up runs traced too: a compiled kernel's dispatcher fills caches of its own
    the first time it runs under tracemalloc (about 200 kB, once), which is set-up, not a
    cost per cycle."""
    tracemalloc.start()
    try:
        for _ in range(500):
            fn()
        base, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(n):
            fn()
        cur, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return cur - base, peak - base


def assert_no_per_cycle_allocation(fn: Callable[[], object], jitter_b: int = 0) -> None:
    """2000 and 20000 calls of ``fn``: what stays allocated must not grow with the number
    of calls (beyond ``jitter_b`` bytes: the float free list's jitter when a step's floats
    change), and the peak may exceed an empty loop's by less than PEAK_BUDGET_B."""
    empty_net, empty_peak = traced(lambda: None, 2000)
    net_short, peak_short = traced(fn, 2000)
    net_long, peak_long = traced(fn, 20000)
    assert net_long <= net_short + jitter_b, "memory held grows with the number of steps"
    assert net_long - empty_net < PEAK_BUDGET_B, (net_long, empty_net)
    assert max(peak_short, peak_long) - empty_peak < PEAK_BUDGET_B, (peak_long, empty_peak)
