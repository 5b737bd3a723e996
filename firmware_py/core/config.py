"""Typed, validated configuration from YAML.

Every configuration object is a frozen dataclass whose fields carry their allowed range in
``field(metadata=...)``. :func:`build` turns a mapping (from ``yaml.safe_load``) into such an
object, checking every key: an unknown key, a wrong type or a value out of range raises
:class:`ConfigError`, whose message names the file, the dotted key and what is allowed. The
CLI turns a ``ConfigError`` into exit status 2.

Config files are found by name (:func:`resolve`): first in the override folder
(``--config-dir`` or the ``RBFBOT_CONFIG_DIR`` environment variable), then in the files
shipped with the package (``config/`` of the repository, package data read with
:mod:`importlib.resources`), so that an installed ``rbfbot`` works from any folder.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
import types
import typing
from collections.abc import Collection
from pathlib import Path
from typing import Any, TypeVar

import yaml

from firmware_py.core.files import FileRefused, read_bounded
from firmware_py.core.yaml_safe import load_text

T = TypeVar("T")

#: Config files larger than this are refused before parsing, bytes.
MAX_FILE_BYTES = 1 << 20


def short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters: error messages never echo a whole
    (possibly huge, possibly secret) value."""
    try:
        text = repr(value)
    except Exception:  # noqa: BLE001 - e.g. a huge int's repr limit
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."

#: Environment variable naming a folder of the robot's own config files (same layout as
#: ``config/``: ``bus/``, ``controller/``, ``daemon/``, ``robot/``, ``scenario/``).
CONFIG_DIR_ENV = "RBFBOT_CONFIG_DIR"
#: The config files shipped with the package (``config/`` in a checkout).
CONFIG_DIR = Path(str(importlib.resources.files("firmware_py.core") / "config_files"))

_override_dir: Path | None = None


def set_config_dir(folder: str | Path | None) -> None:
    """Search ``folder`` before the shipped files (``--config-dir``); None = only
    :data:`CONFIG_DIR_ENV`, if set."""
    global _override_dir
    _override_dir = None if folder is None else Path(folder)


def config_dirs() -> list[Path]:
    """Folders searched by :func:`resolve`, first match wins: ``--config-dir``, else
    ``$RBFBOT_CONFIG_DIR``, then the shipped files."""
    first = _override_dir or (Path(os.environ[CONFIG_DIR_ENV])
                              if os.environ.get(CONFIG_DIR_ENV) else None)
    return [first, CONFIG_DIR] if first is not None else [CONFIG_DIR]


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range."""

    def __init__(self, source: str, key: str, message: str) -> None:
        self.source = source
        self.key = key
        self.message = message
        super().__init__(f"{source}: {key}: {message}" if key else f"{source}: {message}")


def rng(lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
        hi_open: bool = False, doc: str = "") -> dict[str, Any]:
    """Field metadata giving an allowed numeric range (closed unless ``*_open``)."""
    return {"lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open, "doc": doc}


def choice(*allowed: str) -> dict[str, Any]:
    """Field metadata restricting a string to ``allowed``."""
    return {"choices": allowed}


def _range_text(meta: dict[str, Any]) -> str:
    lo, hi = meta.get("lo"), meta.get("hi")
    left = "(" if meta.get("lo_open") else "["
    right = ")" if meta.get("hi_open") else "]"
    return f"{left}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{right}"


def _check_range(value: float, meta: dict[str, Any], source: str, key: str) -> None:
    try:
        finite = math.isfinite(value)
    except OverflowError:  # an int beyond any float
        raise ConfigError(source, key, f"{short(value, 20)} is out of range; allowed "
                                       f"{_range_text(meta)}") from None
    if not finite:
        raise ConfigError(source, key, f"must be a finite number, got {short(value)}")
    lo, hi = meta.get("lo"), meta.get("hi")
    bad = (
        (lo is not None and (value < lo or (meta.get("lo_open") and value == lo)))
        or (hi is not None and (value > hi or (meta.get("hi_open") and value == hi)))
    )
    if bad:
        raise ConfigError(source, key,
                          f"{short(value)} is out of range; allowed {_range_text(meta)}")


def _convert(tp: Any, value: Any, meta: dict[str, Any], source: str, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        errors = []
        for a in inner:
            try:
                return _convert(a, value, meta, source, key)
            except ConfigError as exc:
                errors.append(exc.message)
        raise ConfigError(source, key, "; ".join(errors))
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"must be a mapping, got {type(value).__name__}")
        return build(tp, value, source, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(source, key, f"must be a list, got {type(value).__name__}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(
                _convert(args[0], v, meta, source, f"{key}[{i}]") for i, v in enumerate(value)
            )
        if len(value) != len(args):
            raise ConfigError(source, key, f"must be a list of {len(args)} items, got {len(value)}")
        return tuple(
            _convert(a, v, meta, source, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(source, key, f"must be a mapping, got {type(value).__name__}")
        return dict(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(source, key, f"must be true or false, got {short(value)}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(source, key, f"must be an integer, got {short(value)}")
        _check_range(value, meta, source, key)
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(source, key, f"must be a number, got {short(value)}")
        _check_range(value, meta, source, key)
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(source, key, f"must be a string, got {short(value)}")
        allowed = meta.get("choices")
        if allowed and value not in allowed:
            raise ConfigError(source, key,
                              f"{short(value)} is not allowed; choose one of {list(allowed)}")
        return value
    if tp is Any:
        return value
    raise TypeError(f"unsupported config field type {tp!r} at {key}")


def build(cls: type[T], data: dict[str, Any] | None, source: str, prefix: str = "",
          ignore: Collection[str] = ()) -> T:
    """Build dataclass ``cls`` from ``data``, validating every key (see module doc).

    ``ignore``: top-level keys that belong to another reader of the same file (the plant
    side of a scenario file, the SIL target's section of a bus file); they are skipped, not
    unknown.
    """
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(source, prefix, f"must be a mapping, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(str(k) for k in set(data) - set(fields) - set(ignore))
    if unknown:
        where = f"{prefix}.{unknown[0]}" if prefix else unknown[0]
        raise ConfigError(source, short(where, 80).strip("'"),
                          f"unknown key; allowed keys: {sorted(fields)}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        key = f"{prefix}.{name}" if prefix else name
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], dict(f.metadata), source, key)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(source, key, "required key is missing")
    obj = cls(**kwargs)
    check = getattr(obj, "validate", None)
    if check is not None:
        check(source, prefix)
    return obj


def to_dict(obj: Any) -> Any:
    """A dataclass as plain YAML/JSON-able data (tuples become lists)."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    return obj


def check_path(path: str | os.PathLike[str], source: str = "") -> Path:
    """A path from a user: no NUL byte (raises ConfigError)."""
    text = os.fspath(path)
    if "\x00" in text:
        raise ConfigError(source or short(text), "", "the path contains a NUL byte")
    return Path(text)


def read_limited(path: str | os.PathLike[str], limit: int = MAX_FILE_BYTES,
                 what: str = "file") -> bytes:
    """:func:`firmware_py.core.files.read_bounded` with errors as :class:`ConfigError`."""
    p = check_path(path)
    try:
        return read_bounded(p, limit)
    except FileRefused as exc:
        raise ConfigError(str(p), "", f"refused: {exc.strerror or exc}") from exc
    except OSError as exc:
        raise ConfigError(str(p), "", f"cannot read {what}: {exc.strerror or exc}") from exc


def read_yaml(path: Path) -> dict[str, Any]:
    """Read a YAML mapping with the strict loader (:mod:`firmware_py.core.yaml_safe`); a
    missing, oversized or non-regular file, bad syntax, a duplicate key, too many aliases or
    too deep nesting is a :class:`ConfigError`."""
    source = str(path)
    raw = read_limited(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(source, "", f"not UTF-8 text: {exc.reason} at byte {exc.start}") from exc
    try:
        data = load_text(text)
    except yaml.YAMLError as exc:
        raise ConfigError(source, "", f"invalid YAML: {exc}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(source, "", f"top level must be a mapping, got {type(data).__name__}")
    return data


def load(cls: type[T], path: Path, ignore: Collection[str] = ()) -> T:
    """Read ``path`` and build ``cls`` from it (``ignore``: see :func:`build`)."""
    return build(cls, read_yaml(path), str(path), ignore=ignore)


def known_names(kind: str) -> list[str]:
    """Names of the ``kind`` files (``scenario``, ``robot``, ...) in :func:`config_dirs`."""
    return sorted({q.stem for d in config_dirs() for q in (d / kind).glob("*.yaml")})


def resolve_from(value: str, kind: str, base: Path, source: str, key: str) -> Path:
    """A file named inside another (a scenario's ``robot``, ``true_robot``,
    ``controller``): a relative path is taken from ``base``, the naming file's folder; a
    bare name from the config folders. A file that is not there is an error of the naming
    file (``source``) and its ``key``."""
    p = check_path(value, source)
    if (p.suffix in (".yaml", ".yml") or "/" in value) and not p.is_absolute():
        p = base / p
        if not p.exists():
            raise ConfigError(source, key, f"no such {kind} file {short(str(p), 120)} "
                                           "(a relative path is taken from this file's folder)")
        return p
    try:
        return resolve(value, kind)
    except ConfigError as exc:
        raise ConfigError(source, key, exc.message) from None


def resolve(name_or_path: str, kind: str) -> Path:
    """``<dir>/<kind>/<name>.yaml`` for a bare name, from the first of :func:`config_dirs`
    that has it; a path (``*.yaml``, or an existing file) is returned as it is."""
    p = check_path(name_or_path, f"{kind} {short(name_or_path)}")
    if p.suffix in (".yaml", ".yml") or p.exists():
        return p
    for folder in config_dirs():
        candidate = folder / kind / f"{name_or_path}.yaml"
        if candidate.exists():
            return candidate
    where = " or ".join(str(d / kind) for d in config_dirs())
    raise ConfigError(str(CONFIG_DIR / kind / f"{name_or_path}.yaml"), "",
                      f"no such {kind} in {where}; known: {known_names(kind)}")
