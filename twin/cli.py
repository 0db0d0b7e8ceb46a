"""The twin's subcommands: `act` (one action) and `demo` (one of each, the outcome table)."""

from __future__ import annotations

import argparse
import json
import sys

from twin.labels import ACTIONS


class _ActionChoice(argparse.Action):
    """`--action` with an error that lists the valid actions (argparse's own is terse)."""

    def __call__(self, parser, namespace, value, option_string=None):
        if value not in ACTIONS:
            parser.error(f"unknown action {value!r}; valid actions: {', '.join(ACTIONS)}")
        setattr(namespace, self.dest, value)


def add_commands(sub: argparse._SubParsersAction) -> None:
    act = sub.add_parser(
        "act", help="run one action in the twin and print its outcome",
        description="Sample a seeded scene, let Baxter execute one scripted action and judge its outcome "
                    "from the simulation state.")
    act.add_argument("--action", required=True, action=_ActionChoice, metavar="ACTION",
                     help=f"one of: {', '.join(ACTIONS)}")
    act.add_argument("--seed", type=int, default=0, help="scene and execution seed (default 0)")
    act.add_argument("--gui", action="store_true", help="watch it in the PyBullet GUI")
    act.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    act.set_defaults(handler=_act)

    demo = sub.add_parser(
        "demo", help="one episode of each action, headless, and the outcome table",
        description="Run each of the five actions once (seeds --seed ...) and print the outcome table.")
    demo.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    demo.add_argument("--json", action="store_true", help="print one JSON object per action")
    demo.set_defaults(handler=_demo)


def _act(args: argparse.Namespace) -> int:
    from twin.execution import ExecutionConfig, run_action
    from twin.world import PhysicsError

    try:
        result = run_action(args.action, args.seed, ExecutionConfig(gui=args.gui))
    except PhysicsError as error:
        print(f"physics blow-up, no outcome recorded: {error}", file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps(result.summary()))
    else:
        print(result.describe())
    return 0


def _demo(args: argparse.Namespace) -> int:
    from twin.execution import ExecutionConfig, run_action

    rows = []
    for i, action in enumerate(ACTIONS):
        result = run_action(action, args.seed + i, ExecutionConfig())
        rows.append(result.summary())
        if args.json:
            print(json.dumps(rows[-1]))
    if not args.json:
        print(format_table(rows))
    return 0


def format_table(rows: list[dict]) -> str:
    header = f"{'action':<17} {'seed':>5} {'outcome':<9} {'duration_s':>10} {'track_mm':>8}  detail"
    lines = [header, "-" * len(header)]
    for r in rows:
        outcome = "success" if r["success"] else "failure"
        lines.append(f"{r['action']:<17} {r['seed']:>5} {outcome:<9} {r['duration_s']:>10.2f} "
                     f"{r['tracking_max_mm']:>8.1f}  {r['detail']}")
    return "\n".join(lines)
