"""Fixtures shared by the test modules."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest


@pytest.fixture
def short_dir() -> Iterator[Path]:
    """A short folder under /tmp for Unix socket paths (sun_path holds 107 bytes),
    removed after the test."""
    d = Path(tempfile.mkdtemp(prefix="rbf-", dir="/tmp"))
    try:
        yield d
    finally:
        shutil.rmtree(d, ignore_errors=True)
