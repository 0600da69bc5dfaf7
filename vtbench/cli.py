"""The ``vtbench`` command line.

Each area of the library contributes its sub-commands through an ``add_commands(subparsers)``
function in its own ``cli`` module; this file only assembles them, so adding a command never
touches another area's code.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules that contribute sub-commands; a module that is absent is skipped.
COMMAND_MODULES = (
    "vtbench.sensors.cli",
    "vtbench.eval.cli",
    "vtbench.data.cli",
    "vtbench.bench",
    "vtbench.sim.wrist",
    "vtbench.learning.cli",
    "vtbench.rl",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vtbench", description="Visuo-tactile manipulation benchmark suite"
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
            continue
        module.add_commands(sub)
    return parser


def cli_error(msg: str) -> int:
    """Prints ``error: msg`` to stderr; returns the exit status of a refused command (2)."""
    import sys

    print(f"error: {msg}", file=sys.stderr)
    return 2


def parse_key_values(pairs: list[str], flag: str) -> dict:
    """``KEY=VALUE`` command-line pairs as a dict, VALUE parsed as JSON where it can be."""
    import json

    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} {pair!r} must look like KEY=VALUE")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def _version() -> str:
    from vtbench import __version__

    return f"vtbench {__version__}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
