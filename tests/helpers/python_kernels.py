"""Run the control step's kernels as their Python functions, for a test that wraps one.

The laws' kernels (:mod:`firmware_py.core.jit`) are compiled with numba when it is
installed, and a compiled kernel calls the compiled kernels it was built with: a test that
replaces one (e.g. :func:`firmware_py.control.gain_identifier.channel_tick`, to flip the
least squares' correction) first swaps every kernel of the control modules for its Python
function, which looks its callees up by name at each call. Objects built afterwards hold
their state in lists, as without numba.
"""

from __future__ import annotations

import pytest

from firmware_py.control import (
    cycle,
    filters,
    gain_identifier,
    kanayama,
    odometry,
    rbf_torque,
    references,
    stack,
    torque_guard,
)
from firmware_py.core import jit, pymath, robot

MODULES = (filters, gain_identifier, kanayama, rbf_torque, stack, torque_guard, robot,
           odometry, references, cycle, pymath)


def use_python_kernels(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every compiled kernel of :data:`MODULES` replaced (for the test) by its Python
    function; without numba this changes nothing."""
    for mod in MODULES:
        for name, obj in list(vars(mod).items()):
            if jit.is_compiled(obj):
                monkeypatch.setattr(mod, name, jit.python_of(obj))
