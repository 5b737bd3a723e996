"""docs/options.md, every option of every ``rbfbot`` command, generated from the parsers.

``python -m firmware_py.cli.options_doc > docs/options.md`` writes it;
``tests/integration/test_cli.py`` checks that docs/options.md is exactly this text, so the
list cannot drift from the code.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

from firmware_py.cli.main import build_parser

__all__ = ["markdown"]

HEADING = "# Commands and options"


def _walk(parser: argparse.ArgumentParser, path: str = "rbfbot"
          ) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _walk(sub, f"{path} {name}")


def _name(action: argparse.Action) -> str:
    if action.option_strings:
        return "/".join(action.option_strings)
    return str(action.metavar if isinstance(action.metavar, str) else action.dest).upper()


def markdown() -> str:
    """The whole of docs/options.md, heading included, ending with a newline."""
    lines = [HEADING, "", "Generated from the parsers by"
             " `python -m firmware_py.cli.options_doc > docs/options.md`"
             " (`rbfbot COMMAND --help` says the same).", ""]
    for path, parser in _walk(build_parser()):
        opts = [f"  - `{_name(a)}`: {a.help}" for a in parser._actions
                if not isinstance(a, argparse._SubParsersAction | argparse._HelpAction)
                and a.help != argparse.SUPPRESS]
        if opts:
            lines.append(f"- `{path}`")
            lines += opts
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    print(markdown(), end="")
