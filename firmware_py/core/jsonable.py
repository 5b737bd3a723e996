"""Plain data for ``json.dumps(..., allow_nan=False)``: the one converter for telemetry,
summary files and benchmark files (a figure over no samples is ``null``, never NaN)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["jsonable"]


def jsonable(obj: Any) -> Any:
    """``obj`` with non-finite floats replaced by None, tuples by lists, numpy scalars by
    Python numbers (so that ``json.dumps(..., allow_nan=False)`` accepts it)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, bool | int | str) or obj is None:
        return obj
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    tolist = getattr(obj, "tolist", None)  # numpy array or scalar
    if callable(tolist):
        return jsonable(tolist())
    return str(obj)
