"""`fino-twin`: the command line. Thin: each subcommand parses its arguments into a config
dataclass and calls one importable function; heavy imports happen inside the handlers, so
`fino-twin --help` stays fast. Bad input (a missing file, a wrong value) ends a command with one line that
names it, `fino-twin COMMAND: message`, and exit status 2; FINO_TWIN_TRACEBACK=1 shows the traceback instead."""

from __future__ import annotations

import argparse
import os
import sys

from monitor import cli as monitor_cli
from policies import recovery_cli
from twin import cli as twin_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fino-twin",
        description="A PyBullet digital twin of a Baxter robot that executes the FINO-Net tabletop actions "
        "(push, pick_place, pour, put_in_container, stack_tower), makes them fail, perceives them "
        "and monitors them. Run `fino-twin COMMAND --help` for each command.",
        epilog="Bad input ends a command with one line that names it and exit status 2 (FINO_TWIN_TRACEBACK=1: "
        "the traceback instead).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    twin_cli.add_commands(sub)
    monitor_cli.add_commands(sub)
    recovery_cli.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except _input_errors() as error:  # raised with a message that names the file or value at fault
        if os.environ.get("FINO_TWIN_TRACEBACK"):
            raise
        print(f"fino-twin {args.command}: {error}", file=sys.stderr)
        return 2


def _input_errors() -> tuple[type[Exception], ...]:
    """What bad input raises in every package: a wrong value, a file missing or unwritable, a data set unreadable."""
    from twin.dataset import DatasetError

    return ValueError, OSError, DatasetError


if __name__ == "__main__":
    sys.exit(main())
