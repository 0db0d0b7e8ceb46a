"""`fino-twin`: the command line. Thin: each subcommand parses its arguments into a config
dataclass and calls one importable function; heavy imports happen inside the handlers, so
`fino-twin --help` stays fast."""

from __future__ import annotations

import argparse
import sys

from monitor import cli as monitor_cli
from policies import recovery_cli
from twin import cli as twin_cli


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fino-twin",
        description="A PyBullet digital twin of a Baxter robot that executes the FINO-Net tabletop actions "
                    "(push, pick_place, pour, put_in_container, stack_tower), makes them fail, perceives them "
                    "and monitors them. Run `fino-twin COMMAND --help` for each command.")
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


if __name__ == "__main__":
    sys.exit(main())
