"""Versioned on-disk format for the state of an RBF network.

One file holds one network: the output weights ``W`` (units x outputs), the Gaussian
centres (units x inputs), the per-input widths, a fingerprint of the robot and controller
configuration that produced them, and some bookkeeping. The paper (Section VI, Fig. 14)
reuses converged weights after a reboot; this module is how they survive one.

Format, version 1: a single UTF-8 JSON document::

    {"format": "rbfbot-weights", "version": 1,
     "shape": {"units": 6, "inputs": 2, "outputs": 2},
     "weights": [[...], ...], "centres": [[...], ...], "widths": [...],
     "fingerprint": "...", "update_count": 123,
     "created_unix_s": 1.7e9, "saved_unix_s": 1.7e9, "meta": {"scenario": "..."},
     "checksum": "sha256:<64 hex digits>"}

The checksum is SHA-256 over the canonical JSON of the document without the ``checksum``
key: ``json.dumps(doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
allow_nan=False)`` encoded as UTF-8 (pure ASCII, given ``ensure_ascii``). On load it is
recomputed from the parsed document, so it protects the values, not the layout of the
file (indentation may change; a changed number may not). Floats are written with Python's
shortest round-trip ``repr``, so every float64 value, including ``-0.0`` and subnormals,
loads back bit for bit. NaN and infinities are refused on save and on load.

``meta`` holds strings only; with a law that learns its input gain it carries rho_hat as
``"rho_v"`` and ``"rho_w"`` (:data:`GAIN_KEYS`, shortest round-trip reprs), which must
parse as finite numbers > 0.

Version 1 is strict: unknown or missing keys, duplicate keys, wrong types or inconsistent
shapes make a file :class:`WeightsCorrupt`. A new key needs a new version.

:func:`save` is atomic: it writes a temporary ``.<name>.<random>.tmp`` file in the target's
folder, fsyncs it, renames it over the target with :func:`os.replace` and fsyncs the folder.
A crash leaves either the old file or the new one, plus at worst a stray ``*.tmp`` file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import hmac
import json
import math
import operator
import os
import re
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from firmware_py.core.files import atomic_write, fsync_dir, read_bounded
from firmware_py.persistence.weights_errors import WeightsCorrupt, WeightsError, WeightsMismatch

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FIT_RTOL",
    "FIT_ATOL",
    "RbfWeights",
    "WeightsError",
    "WeightsCorrupt",
    "WeightsMismatch",
    "dumps",
    "loads",
    "save",
    "load",
    "check_fits",
    "checksum_of",
    "fsync_dir",
    "NetworkShape",
]

FORMAT_NAME = "rbfbot-weights"
#: A weights file larger than this is refused before it is parsed (a real one is a few kB).
MAX_FILE_BYTES = 1 << 20
FORMAT_VERSION = 1

#: Tolerances used by :func:`check_fits` to compare centres and widths. They only absorb
#: float noise from recomputing the same configuration; any real change is far larger.
FIT_RTOL = 1e-9
FIT_ATOL = 1e-12

_KEYS = frozenset(
    {
        "format",
        "version",
        "shape",
        "weights",
        "centres",
        "widths",
        "fingerprint",
        "update_count",
        "created_unix_s",
        "saved_unix_s",
        "meta",
        "checksum",
    }
)
_SHAPE_KEYS = frozenset({"units", "inputs", "outputs"})


@dataclass(frozen=True, slots=True)
class NetworkShape:
    """What a weights file must match to be loaded into a controller: the units' centres
    (units x inputs), the per-input widths, the number of outputs, and the fingerprint of
    the robot and controller configuration it was learnt for.

    Built by :meth:`firmware_py.scenario.spec.Resolved.network_shape`; the runner, the
    daemon, ``rbfbot scenario --load-weights`` and ``rbfbot weights`` all check against it
    with :func:`check_fits`, under one policy.
    """

    centres: tuple[tuple[float, ...], ...]
    widths: tuple[float, ...]
    n_outputs: int
    fingerprint: str

    @property
    def n_units(self) -> int:
        return len(self.centres)

    @property
    def n_inputs(self) -> int:
        return len(self.widths)

    @property
    def dims(self) -> tuple[int, int, int]:
        """``(units, inputs, outputs)``, as :attr:`RbfWeights.shape`."""
        return (self.n_units, self.n_inputs, self.n_outputs)

    def record(self, weights: npt.ArrayLike, update_count: int, *,
               created_unix_s: float | None = None,
               meta: Mapping[str, str] | None = None,
               gain_estimate: tuple[float, float] | None = None) -> RbfWeights:
        """A weights record of this network, saved now (created ``created_unix_s``), with
        the law's input-gain estimate rho_hat when it learns one (:data:`GAIN_KEYS`)."""
        now = time.time()
        meta = dict(meta or {})
        if gain_estimate is not None:
            meta.update(zip(GAIN_KEYS, (repr(float(x)) for x in gain_estimate), strict=True))
        return RbfWeights(weights=np.array(weights, dtype=float),
                          centres=np.array(self.centres, dtype=float),
                          widths=np.array(self.widths, dtype=float),
                          fingerprint=self.fingerprint, update_count=update_count,
                          created_unix_s=now if created_unix_s is None else created_unix_s,
                          saved_unix_s=now, meta=meta)
_CHECKSUM_RE = re.compile(r"^sha256:[0-9a-f]{64}$")


# --------------------------------------------------------------------------- data


def _frozen_array(value: npt.ArrayLike, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ValueError(f"{name} must be an array of numbers: {exc}") from exc
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class RbfWeights:
    """The persistent state of one RBF network.

    The arrays are copied to read-only float64 arrays on construction. Shapes must be
    consistent (``weights`` is (units, outputs), ``centres`` (units, inputs), ``widths``
    (inputs,)); values are only checked (finite, widths > 0) when saving or loading, so a
    diverged network can still be held in memory and inspected.

    Instances compare by identity; use :meth:`identical` for a bitwise comparison.
    """

    weights: np.ndarray
    centres: np.ndarray
    widths: np.ndarray
    fingerprint: str
    update_count: int
    created_unix_s: float
    saved_unix_s: float
    meta: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        weights = _frozen_array(self.weights, "weights")
        centres = _frozen_array(self.centres, "centres")
        widths = _frozen_array(self.widths, "widths")
        if weights.ndim != 2 or weights.shape[0] < 1 or weights.shape[1] < 1:
            raise ValueError(f"weights must have shape (units, outputs), got {weights.shape}")
        if centres.ndim != 2 or centres.shape[0] != weights.shape[0] or centres.shape[1] < 1:
            raise ValueError(
                f"centres must have shape (units={weights.shape[0]}, inputs), got {centres.shape}"
            )
        if widths.shape != (centres.shape[1],):
            raise ValueError(
                f"widths must have shape (inputs={centres.shape[1]},), got {widths.shape}"
            )
        if not isinstance(self.fingerprint, str):
            raise TypeError(f"fingerprint must be a str, got {type(self.fingerprint).__name__}")
        if isinstance(self.update_count, bool):
            raise TypeError("update_count must be an int, got bool")
        update_count = operator.index(self.update_count)
        if not isinstance(self.meta, Mapping):
            raise TypeError(f"meta must be a mapping of str to str, got {type(self.meta)}")
        meta = dict(self.meta)
        for key, value in meta.items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise TypeError(f"meta must map str to str, got {key!r}: {value!r}")
        set_ = object.__setattr__
        set_(self, "weights", weights)
        set_(self, "centres", centres)
        set_(self, "widths", widths)
        set_(self, "update_count", update_count)
        set_(self, "created_unix_s", float(self.created_unix_s))
        set_(self, "saved_unix_s", float(self.saved_unix_s))
        set_(self, "meta", meta)

    @classmethod
    def create(
        cls,
        weights: npt.ArrayLike,
        centres: npt.ArrayLike,
        widths: npt.ArrayLike,
        fingerprint: str,
        *,
        update_count: int = 0,
        meta: Mapping[str, str] | None = None,
        now: float | None = None,
    ) -> RbfWeights:
        """Build a record whose created and saved times are ``now`` (default: the clock)."""
        stamp = time.time() if now is None else float(now)
        return cls(
            weights=np.asarray(weights),
            centres=np.asarray(centres),
            widths=np.asarray(widths),
            fingerprint=fingerprint,
            update_count=update_count,
            created_unix_s=stamp,
            saved_unix_s=stamp,
            meta=dict(meta or {}),
        )

    @property
    def n_units(self) -> int:
        """Number of Gaussian units (rows of ``weights`` and ``centres``)."""
        return int(self.weights.shape[0])

    @property
    def n_inputs(self) -> int:
        """Dimension of the network input (columns of ``centres``)."""
        return int(self.centres.shape[1])

    @property
    def n_outputs(self) -> int:
        """Number of network outputs (columns of ``weights``)."""
        return int(self.weights.shape[1])

    @property
    def shape(self) -> tuple[int, int, int]:
        """``(units, inputs, outputs)``."""
        return (self.n_units, self.n_inputs, self.n_outputs)

    @property
    def frobenius_norm(self) -> float:
        """Frobenius norm ``|W|_F`` of the weight matrix."""
        return float(np.linalg.norm(self.weights))

    def stamped(self, saved_unix_s: float | None = None) -> RbfWeights:
        """Copy with ``saved_unix_s`` set to the given time (default: now)."""
        stamp = time.time() if saved_unix_s is None else float(saved_unix_s)
        return dataclasses.replace(self, saved_unix_s=stamp)

    def identical(self, other: RbfWeights) -> bool:
        """True when every field is equal and the arrays are bitwise identical."""

        def same(a: np.ndarray, b: np.ndarray) -> bool:
            return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()

        return (
            same(self.weights, other.weights)
            and same(self.centres, other.centres)
            and same(self.widths, other.widths)
            and self.fingerprint == other.fingerprint
            and self.update_count == other.update_count
            and _same_float(self.created_unix_s, other.created_unix_s)
            and _same_float(self.saved_unix_s, other.saved_unix_s)
            and self.meta == other.meta
        )


def _same_float(a: float, b: float) -> bool:
    return np.float64(a).tobytes() == np.float64(b).tobytes()


# --------------------------------------------------------------------------- encoding


def _canonical(doc: Mapping[str, Any]) -> bytes:
    return json.dumps(
        doc, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False
    ).encode("utf-8")


def checksum_of(doc: Mapping[str, Any]) -> str:
    """``"sha256:<hex>"`` of the canonical JSON of ``doc`` without its ``checksum`` key."""
    body = {key: value for key, value in doc.items() if key != "checksum"}
    return "sha256:" + hashlib.sha256(_canonical(body)).hexdigest()


def _first_bad(arr: np.ndarray, bad: np.ndarray) -> str:
    index = tuple(int(i) for i in np.argwhere(bad)[0])
    where = ", ".join(str(i) for i in index)
    return f"{int(bad.sum())} value(s), first at [{where}] = {arr[index]!r}"


GAIN_KEYS: Final = ("rho_v", "rho_w")
"""``meta`` keys of the input-gain estimate rho_hat (effective mass and yaw inertia over
the nominal robot's) learnt with the weights; absent when the law does not learn it."""


def gain_estimate_of(w: RbfWeights) -> tuple[float, float] | None:
    """The rho_hat stored with ``w`` (finite, > 0: checked on load), or None."""
    if not all(k in w.meta for k in GAIN_KEYS):
        return None
    return float(w.meta[GAIN_KEYS[0]]), float(w.meta[GAIN_KEYS[1]])


def _check_gain(w: RbfWeights, source: str, verb: str) -> None:
    present = [k for k in GAIN_KEYS if k in w.meta]
    if not present:
        return
    for k in GAIN_KEYS:
        text = w.meta.get(k)
        try:
            value = float(text) if text is not None else math.nan
        except ValueError:
            value = math.nan
        if not (math.isfinite(value) and value > 0.0):
            raise WeightsCorrupt(
                f"{source}: {verb}: meta {k} must be a finite number > 0 (the input-gain "
                f"estimate; {' and '.join(GAIN_KEYS)} come together), got {text!r}",
                source=source,
                code="invalid",
            )


def _check_values(w: RbfWeights, source: str, verb: str) -> None:
    """Refuse values a network cannot use: non-finite numbers, widths <= 0, bad counts,
    an input-gain estimate that is not a finite number > 0."""
    for name in ("weights", "centres", "widths"):
        arr: np.ndarray = getattr(w, name)
        bad = ~np.isfinite(arr)
        if bad.any():
            raise WeightsCorrupt(
                f"{source}: {verb}: non-finite {name}: {_first_bad(arr, bad)}",
                source=source,
                code="nonfinite",
            )
    bad = w.widths <= 0.0
    if bad.any():
        raise WeightsCorrupt(
            f"{source}: {verb}: widths must be > 0: {_first_bad(w.widths, bad)}",
            source=source,
            code="invalid",
        )
    for name in ("created_unix_s", "saved_unix_s"):
        if not np.isfinite(getattr(w, name)):
            raise WeightsCorrupt(
                f"{source}: {verb}: {name} is not finite", source=source, code="nonfinite"
            )
    if w.update_count < 0:
        raise WeightsCorrupt(
            f"{source}: {verb}: update_count is negative ({w.update_count})",
            source=source,
            code="invalid",
        )
    _check_gain(w, source, verb)


def _body(w: RbfWeights) -> dict[str, Any]:
    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "shape": {"units": w.n_units, "inputs": w.n_inputs, "outputs": w.n_outputs},
        "weights": w.weights.tolist(),
        "centres": w.centres.tolist(),
        "widths": w.widths.tolist(),
        "fingerprint": w.fingerprint,
        "update_count": w.update_count,
        "created_unix_s": w.created_unix_s,
        "saved_unix_s": w.saved_unix_s,
        "meta": dict(w.meta),
    }


def dumps(w: RbfWeights, *, target: str = "<bytes>") -> bytes:
    """Encode ``w`` as a version-1 document (UTF-8 bytes, one matrix row per line).

    Raises:
        WeightsCorrupt: when a value is non-finite, a width is not positive or the update
            count is negative (``target`` names the destination in the message).
    """
    _check_values(w, target, "refusing to save")
    doc = _body(w)
    doc["checksum"] = checksum_of(doc)
    lines: list[str] = []
    for key, value in doc.items():
        if key in ("weights", "centres"):
            rows = ",\n    ".join(json.dumps(row, allow_nan=False) for row in value)
            text = "[\n    " + rows + "\n  ]"
        else:
            text = json.dumps(value, allow_nan=False, ensure_ascii=False)
        lines.append(f"  {json.dumps(key)}: {text}")
    return ("{\n" + ",\n".join(lines) + "\n}\n").encode("utf-8")


# --------------------------------------------------------------------------- decoding


class _DocError(ValueError):
    """Raised by the JSON hooks; carries a readable reason."""


def _reject_constant(name: str) -> Any:
    raise _DocError(f"non-finite number {name}")


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _DocError(f"duplicate key {key!r}")
        out[key] = value
    return out


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _matrix(value: Any, rows: int, cols: int, name: str, source: str) -> np.ndarray:
    def fail(why: str) -> WeightsCorrupt:
        return WeightsCorrupt(f"{source}: {name}: {why}", source=source, code="invalid")

    if not isinstance(value, list) or len(value) != rows:
        raise fail(f"expected a list of {rows} rows")
    for i, row in enumerate(value):
        if not isinstance(row, list) or len(row) != cols:
            raise fail(f"row {i} is not a list of {cols} numbers")
        for j, item in enumerate(row):
            if not _is_number(item):
                raise fail(f"[{i}][{j}] is not a number: {item!r}")
    try:
        return np.array(value, dtype=np.float64)
    except OverflowError as exc:
        raise fail(f"a number is out of float64 range ({exc})") from exc


def _vector(value: Any, length: int, name: str, source: str) -> np.ndarray:
    if not isinstance(value, list) or len(value) != length:
        raise WeightsCorrupt(
            f"{source}: {name}: expected a list of {length} numbers", source=source, code="invalid"
        )
    return _matrix([value], 1, length, name, source)[0]


def loads(data: bytes, source: str = "<bytes>") -> RbfWeights:
    """Decode and verify a version-1 document; ``source`` names it in error messages.

    Raises:
        WeightsCorrupt: the data is not UTF-8 JSON, is truncated, is not an rbfbot weights
            document, has another version, fails its checksum, is malformed or holds a
            non-finite number.
    """

    def corrupt(code: str, why: str) -> WeightsCorrupt:
        return WeightsCorrupt(f"{source}: {why}", source=source, code=code)

    try:
        text = bytes(data).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise corrupt("parse", f"not valid UTF-8 ({exc})") from exc
    if not text.strip():
        raise corrupt("parse", "empty file")
    try:
        doc = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_unique_keys)
    except _DocError as exc:
        raise corrupt("nonfinite" if "non-finite" in str(exc) else "parse", str(exc)) from exc
    except (ValueError, RecursionError) as exc:
        raise corrupt("parse", f"does not parse as JSON (truncated or damaged?): {exc}") from exc

    if not isinstance(doc, dict) or doc.get("format") != FORMAT_NAME:
        raise corrupt("format", f"not an {FORMAT_NAME!r} document")
    version = doc.get("version")
    if not _is_int(version):
        raise corrupt("version", f"invalid version {version!r}")
    if version != FORMAT_VERSION:
        raise corrupt(
            "version", f"unsupported version {version} (this build reads {FORMAT_VERSION})"
        )
    stored = doc.get("checksum")
    if not isinstance(stored, str) or not _CHECKSUM_RE.match(stored):
        raise corrupt("checksum", f"missing or malformed checksum {stored!r}")
    try:
        actual = checksum_of(doc)
    except ValueError as exc:  # a number such as 1e999 parsed as infinity
        raise corrupt("nonfinite", f"a number is out of float64 range ({exc})") from exc
    if not hmac.compare_digest(stored, actual):
        raise corrupt(
            "checksum",
            f"checksum mismatch (file says {stored[:19]}..., content hashes to "
            f"{actual[:19]}...): "
            "the file was modified or damaged",
        )

    keys = set(doc)
    if keys != _KEYS:
        missing = sorted(_KEYS - keys)
        extra = sorted(keys - _KEYS)
        raise corrupt(
            "invalid", f"wrong keys for version 1 (missing {missing}, unexpected {extra})"
        )
    shape = doc["shape"]
    if (
        not isinstance(shape, dict)
        or set(shape) != _SHAPE_KEYS
        or not all(_is_int(shape[k]) and shape[k] >= 1 for k in _SHAPE_KEYS)
    ):
        raise corrupt("invalid", f"shape must hold positive ints units, inputs, outputs: {shape!r}")
    units, inputs, outputs = shape["units"], shape["inputs"], shape["outputs"]
    weights = _matrix(doc["weights"], units, outputs, "weights", source)
    centres = _matrix(doc["centres"], units, inputs, "centres", source)
    widths = _vector(doc["widths"], inputs, "widths", source)
    if not isinstance(doc["fingerprint"], str):
        raise corrupt("invalid", "fingerprint is not a string")
    update_count = doc["update_count"]
    if not _is_int(update_count):
        raise corrupt("invalid", f"update_count is not an int: {update_count!r}")
    for key in ("created_unix_s", "saved_unix_s"):
        if not _is_number(doc[key]):
            raise corrupt("invalid", f"{key} is not a number: {doc[key]!r}")
    meta = doc["meta"]
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise corrupt("invalid", "meta must be an object of strings")
    try:
        w = RbfWeights(
            weights=weights,
            centres=centres,
            widths=widths,
            fingerprint=doc["fingerprint"],
            update_count=update_count,
            created_unix_s=float(doc["created_unix_s"]),
            saved_unix_s=float(doc["saved_unix_s"]),
            meta=meta,
        )
    except (TypeError, ValueError, OverflowError) as exc:
        raise corrupt("invalid", str(exc)) from exc
    _check_values(w, source, "refusing to load")
    return w


# --------------------------------------------------------------------------- files


def save(path: str | os.PathLike[str], w: RbfWeights) -> None:
    """Write ``w`` to ``path`` atomically and durably.

    Writes ``.<name>.<random>.tmp`` next to the target, flushes and fsyncs it, renames it
    over the target with :func:`os.replace`, then fsyncs the folder. On any error the
    temporary file is removed and the old target (if any) is left untouched. The folder must
    exist. The file is written exactly as given (``saved_unix_s`` is not changed here).

    Raises:
        WeightsCorrupt: ``w`` holds values that cannot be saved (see :func:`dumps`).
        OSError: the file could not be written.
    """
    target = Path(path)
    atomic_write(target, dumps(w, target=str(target)))


def load(path: str | os.PathLike[str]) -> RbfWeights:
    """Read and verify the weights file at ``path``.

    Raises:
        WeightsCorrupt: see :func:`loads`; the message names ``path``.
        OSError: the file cannot be read (for example it does not exist).
    """
    target = Path(path)
    return loads(read_bounded(target, MAX_FILE_BYTES), source=str(target))


# --------------------------------------------------------------------------- fitting


def _compare(name: str, saved: np.ndarray, expected: npt.ArrayLike, source: str) -> None:
    want = np.asarray(expected, dtype=np.float64)
    if want.shape != saved.shape:
        raise WeightsMismatch(
            f"{source}: {name} have shape {saved.shape}, the controller's have {want.shape}",
            source=source,
            code=name,
        )
    if not np.allclose(saved, want, rtol=FIT_RTOL, atol=FIT_ATOL):
        deviation = float(np.max(np.abs(saved - want)))
        raise WeightsMismatch(
            f"{source}: {name} differ from the controller's (max deviation {deviation:.6g}); "
            "the weights were learned for another network",
            source=source,
            code=name,
        )


def check_fits(w: RbfWeights, shape: NetworkShape, *, source: str = "<weights>",
               force: bool = False) -> None:
    """The one fit policy: ``w`` fits the network ``shape`` describes.

    The dimensions must be equal, and the centres and widths equal within
    ``numpy.allclose(rtol=FIT_RTOL, atol=FIT_ATOL)``: weights of another network cannot be
    used at all. The fingerprint (robot, RBF settings, rate) must be equal too, unless
    ``force``: weights learnt for another robot are refused unless the user says so.
    ``source`` names the file in the message.

    Raises:
        WeightsMismatch: with ``code`` one of ``shape``, ``centres``, ``widths``,
            ``fingerprint``.
    """
    units, inputs, outputs = shape.dims
    if w.shape != shape.dims:
        raise WeightsMismatch(
            f"{source}: network shape {w.n_units} units x {w.n_inputs} inputs -> "
            f"{w.n_outputs} outputs does not fit the controller's {units} x {inputs} -> "
            f"{outputs}",
            source=source,
            code="shape",
        )
    _compare("centres", w.centres, shape.centres, source)
    _compare("widths", w.widths, shape.widths, source)
    if not force and w.fingerprint != shape.fingerprint:
        raise WeightsMismatch(
            f"{source}: fingerprint {w.fingerprint[:16]!r} does not match the current "
            f"configuration's {shape.fingerprint[:16]!r}: the weights were learnt for another "
            "robot, RBF setting or control rate (--force loads them anyway)",
            source=source,
            code="fingerprint",
        )
