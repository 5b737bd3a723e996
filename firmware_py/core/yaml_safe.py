"""A YAML loader for files from users: bounded, strict and predictable.

On top of PyYAML's ``SafeLoader`` (which never executes tags):

* numbers follow YAML 1.2's core schema: no base-60 (``50:00`` is a string, not 3000), no
  ``0o``/``0x``-less octals, no underscores;
* a duplicate key in a mapping is an error (PyYAML silently keeps the last one);
* at most :data:`MAX_ALIASES` aliases per document (a "billion laughs" expansion is refused
  before anything is built) and at most :data:`MAX_DEPTH` levels of nesting (no
  RecursionError);

:func:`load_text` raises :class:`YamlLimitError` (a ``yaml.YAMLError``) with the position.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.nodes import MappingNode, Node

__all__ = ["MAX_ALIASES", "MAX_DEPTH", "StrictLoader", "YamlLimitError", "load_text"]

#: Aliases allowed in one document.
MAX_ALIASES = 64
#: Nesting levels allowed (mappings and sequences).
MAX_DEPTH = 32

_INT_12 = re.compile(r"^(?:[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+)$")
_FLOAT_12 = re.compile(
    r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?"
    r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")


class YamlLimitError(yaml.YAMLError):
    """A duplicate key, too many aliases or too deep nesting."""


class StrictLoader(yaml.SafeLoader):
    """See the module doc."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._aliases = 0
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:  # type: ignore[override]
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_ALIASES:
                raise YamlLimitError(f"more than {MAX_ALIASES} aliases "
                                     f"{self.peek_event().start_mark}")
        self._depth += 1
        try:
            if self._depth > MAX_DEPTH:
                raise YamlLimitError(f"nested deeper than {MAX_DEPTH} levels "
                                     f"{self.peek_event().start_mark}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        seen: set[Any] = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                duplicate = key in seen
            except TypeError:
                continue  # an unhashable key: PyYAML itself reports it
            if duplicate:
                raise YamlLimitError(f"duplicate key {str(key)[:40]!r} {key_node.start_mark}")
            seen.add(key)
        return super().construct_mapping(node, deep)


def _yaml12_resolvers() -> None:
    """Replace the YAML 1.1 int and float resolvers of :class:`StrictLoader` by 1.2's."""
    resolvers = {k: [(tag, rx) for tag, rx in v
                     if tag not in ("tag:yaml.org,2002:int", "tag:yaml.org,2002:float")]
                 for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
    StrictLoader.yaml_implicit_resolvers = resolvers
    StrictLoader.add_implicit_resolver("tag:yaml.org,2002:int", _INT_12,
                                       list("-+0123456789"))
    StrictLoader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT_12,
                                       list("-+0123456789."))


def _construct_int(loader: StrictLoader, node: Node) -> int:
    text = str(loader.construct_scalar(node))  # type: ignore[arg-type]
    if text.startswith(("0o", "0x")):
        return int(text, 0)
    return int(text, 10)


def _construct_float(loader: StrictLoader, node: Node) -> float:
    text = str(loader.construct_scalar(node)).lower()  # type: ignore[arg-type]
    if text.endswith(".inf"):
        return float("-inf") if text.startswith("-") else float("inf")
    if text == ".nan":
        return float("nan")
    return float(text)


_yaml12_resolvers()
StrictLoader.add_constructor("tag:yaml.org,2002:int", _construct_int)
StrictLoader.add_constructor("tag:yaml.org,2002:float", _construct_float)


def load_text(text: str) -> Any:
    """Parse one YAML document with :class:`StrictLoader`."""
    return yaml.load(text, Loader=StrictLoader)  # noqa: S506 - a SafeLoader subclass
