"""The command line's own errors and its one error format.

Every ``rbfbot`` command reports a failure as one line, ``rbfbot <command>: <what>:
<detail>``, on stderr, with exit status 2 for usage and configuration errors, 1 for a
failure while running (no drives, a lost bus) and 130 after Ctrl-C.
"""

from __future__ import annotations

import importlib.util

__all__ = ["UsageError", "require_module"]


class UsageError(ValueError):
    """A command line that cannot be carried out as given (exit status 2)."""


def require_module(module: str, what: str, install: str) -> None:
    """Fail before any work when an optional library is missing (e.g. pyarrow for Parquet).

    Raises:
        UsageError: naming ``what`` needs it and the command that installs it.
    """
    if importlib.util.find_spec(module) is None:
        raise UsageError(f"{what} needs {module}, which is not installed: {install}")
