"""One logging set-up for every command: level names in any case, one line format."""

from __future__ import annotations

import logging
import sys

__all__ = ["LEVELS", "parse_level", "setup_logging"]

#: Level names accepted by ``--log-level`` (any case).
LEVELS = ("debug", "info", "warning", "error")

FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def parse_level(name: str | None, default: str = "warning") -> int:
    """The logging level for ``name`` (case-insensitive), or ``default``'s when None.

    Raises:
        ValueError: ``name`` is not one of :data:`LEVELS`.
    """
    text = (name or default).lower()
    if text not in LEVELS:
        raise ValueError(f"unknown log level {name!r}; choose one of {list(LEVELS)}")
    return getattr(logging, text.upper())


def setup_logging(level: str | None, default: str = "warning",
                  loggers: tuple[str, ...] = ()) -> int:
    """Log to stderr at ``level`` (or ``default``); ``loggers`` are set to the same level
    (for packages whose loggers may have been set elsewhere). Returns the level."""
    lvl = parse_level(level, default)
    logging.basicConfig(level=lvl, stream=sys.stderr, format=FORMAT)
    for name in loggers:
        logging.getLogger(name).setLevel(lvl)
    return lvl
