"""`fino-twin recover | train-policy`: closed-loop episodes with a recovery policy, and the learned policy.

`add_commands(subparsers)` registers them; each handler parses its arguments into a config dataclass and calls
one importable function (`policies.evaluate.evaluate`, `policies.training.train_policy`). The simulator and
torch are imported inside the handlers, so `fino-twin --help` stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from monitor.cli import choice_list, common_options
from policies import ENV_IDS, LEARNED_BASES, TASKS
from policies import POLICIES as POLICY_NAMES

_FORMATTER = argparse.ArgumentDefaultsHelpFormatter


_policy_list = choice_list(POLICY_NAMES, "policy")


def _policy(value: str) -> tuple[str, ...]:
    if value not in POLICY_NAMES:
        raise argparse.ArgumentTypeError(f"unknown policy {value!r}; valid: {', '.join(POLICY_NAMES)}")
    return (value,)


def _env_id(value: str) -> str:
    if value not in ENV_IDS:
        raise argparse.ArgumentTypeError(f"unknown environment id {value!r}; valid: {', '.join(ENV_IDS)}")
    return value


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--monitor",
        default=None,
        metavar="CKPT",
        help="FINO-Net checkpoint in the loop, or a run folder (its best.pt) (default: the shipped "
        "policies/assets/monitor.pt; 'none': no monitor, for open_loop and oracle only)",
    )
    p.add_argument("--episodes", type=int, default=20, help="episodes (per policy)")
    p.add_argument("--mix", choices=("paper", "balanced"), default="paper", help="the generator's mix of faults")
    p.add_argument(
        "--task",
        choices=TASKS,
        default="mix",
        help="mix: the action drawn from the mix too; an action; compound: pour, put_in_container, push",
    )
    p.add_argument("--workers", type=int, default=None, help="parallel processes (default: the number of CPUs)")
    p.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="where the episodes run: local worker processes, or Ray (a local instance, or the cluster "
        "$RAY_ADDRESS names); the same episodes and figures either way",
    )
    p.add_argument(
        "--env",
        type=_env_id,
        default="fino_twin/BaxterRecovery-v0",
        metavar="ID",
        help=f"environment id, one of: {', '.join(ENV_IDS)}",
    )
    p.add_argument(
        "--fault-persist",
        type=float,
        default=None,
        metavar="P",
        help="probability that the injected fault persists on a retry (default: EnvConfig's)",
    )
    p.add_argument(
        "--interval",
        type=float,
        default=None,
        metavar="S",
        help="decision interval, s of simulated time (default: EnvConfig's)",
    )
    p.add_argument(
        "--detect-threshold",
        type=float,
        default=None,
        metavar="P",
        help="the monitor's failure probability that counts as a confident verdict, for the time to "
        "detection (default: EnvConfig's)",
    )
    p.add_argument(
        "--sensors",
        choices=("rgbda", "rgbd"),
        default="rgbda",
        help="what the robot senses: rgbda (camera and microphone) or rgbd (no microphone: faster, for a "
        "monitor without audio)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def add_commands(subparsers) -> None:
    """Register `recover` and `train-policy` on the top-level parser's subparsers."""
    p = subparsers.add_parser(
        "recover",
        parents=[common_options(torch_options=False, json_line=True)],
        formatter_class=_FORMATTER,
        help="run closed-loop episodes with a recovery policy and report",
        description="Run episodes of the recovery env (the monitor watching, a policy choosing continue, stop or "
        "retry every decision interval) in parallel processes and report task success, damage, time "
        "to detection, false stops on successful executions and retries, with 95% confidence "
        "intervals. --compare runs several policies on the very same episodes. With --out, a report "
        "folder (summary.md with a per-fault table, results.json, plots, episode GIFs). With --json "
        "the last line printed is one JSON object of the figures.",
    )
    group = p.add_mutually_exclusive_group(required=True)
    group.add_argument("--policy", type=_policy, metavar="NAME", help=f"one of: {', '.join(POLICY_NAMES)}")
    group.add_argument(
        "--compare",
        type=_policy_list,
        metavar="A,B,...",
        help="comma-separated policies, each run on the same episodes (e.g. open_loop,rule,oracle)",
    )
    _common(p)
    p.add_argument("--seed", type=int, default=0, help="episode i is reset with seed SEED*1000000+i")
    p.add_argument(
        "--learned",
        type=Path,
        default=None,
        metavar="FILE",
        help="the learned policy's file (fino-twin train-policy; default: the shipped "
        "policies/assets/learned.json, learned with the shipped monitor)",
    )
    p.add_argument(
        "--rule",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="a RuleConfig field of the rule policy (pour_stop, failure, patience, min_progress); repeatable",
    )
    p.add_argument("--out", type=Path, default=None, help="report folder")
    p.add_argument("--gifs", type=int, default=2, help="episodes per policy saved as GIFs in the report (needs --out)")
    p.set_defaults(func=_recover)

    p = subparsers.add_parser(
        "train-policy",
        parents=[common_options(torch_options=False, json_line=True)],
        formatter_class=_FORMATTER,
        help="learn the recovery policy (tabular Monte Carlo control)",
        description="Every-visit Monte Carlo control of a tabular action-value function on the recovery env, with "
        "the monitor in the loop and epsilon-greedy exploration; writes the table as JSON. "
        "Its episodes have other seeds than recover's default ones.",
    )
    p.add_argument("--out", type=Path, required=True, help="policy file to write (JSON)")
    _common(p)
    p.set_defaults(episodes=200)
    p.add_argument("--seed", type=int, default=1, help="training episode i is reset with seed SEED*1000000+i")
    p.add_argument(
        "--base",
        choices=LEARNED_BASES,
        default="rule",
        help="what the policy does where its table knows too little (and explores around): the rule "
        "policy's action, or continue",
    )
    p.add_argument(
        "--min-visits",
        type=int,
        default=3,
        metavar="N",
        help="tries of an action in a state before its learned value may overrule the base",
    )
    p.add_argument(
        "--confidence",
        type=float,
        default=1.0,
        metavar="Z",
        help="standard errors by which an action's mean return must beat the base's to overrule it (0: plain greedy)",
    )
    p.set_defaults(func=_train_policy)


def _resolve_monitor(args, needed: bool) -> Path | None:
    """--monitor, the shipped default, or None ('none'); a missing file is named."""
    from policies.env_config import DEFAULT_MONITOR

    if args.monitor is None:
        if not DEFAULT_MONITOR.is_file():
            raise FileNotFoundError(
                f"the shipped monitor {DEFAULT_MONITOR} is missing; pass --monitor CKPT "
                "(or --monitor none for open_loop and oracle without a monitor)"
            )
        return DEFAULT_MONITOR
    if args.monitor.lower() == "none":
        if needed:
            raise ValueError("the rule and learned policies act on the monitor's verdict; give --monitor CKPT")
        return None
    path = Path(args.monitor)
    if path.is_dir():  # a run folder, as train and ensemble write it: its best.pt, else last.pt
        from monitor.runs import resolve_run

        return resolve_run(path)[1]
    if not path.is_file():
        raise FileNotFoundError(f"monitor checkpoint {path} does not exist")
    return path


def _rule_fields(pairs: list[str]) -> dict:
    """--rule FIELD=VALUE pairs -> RuleConfig fields (numbers), each field checked by name."""
    from dataclasses import fields

    from policies.baselines import RuleConfig

    known = {f.name: f.type for f in fields(RuleConfig)}
    out = {}
    for pair in pairs:
        name, _, value = pair.partition("=")
        if name not in known or not value:
            raise ValueError(f"--rule {pair!r}: expected FIELD=VALUE with FIELD one of {', '.join(known)}")
        try:
            out[name] = int(value) if known[name] in (int, "int") else float(value)
        except ValueError:
            raise ValueError(f"--rule {pair!r}: {value!r} is not a number") from None
    return out


def _env_overrides(args) -> dict:
    env = {"sensors": args.sensors}
    if args.fault_persist is not None:
        env["fault_persist_prob"] = args.fault_persist
    if args.interval is not None:
        env["decision_interval_s"] = args.interval
    if args.detect_threshold is not None:
        env["detect_threshold"] = args.detect_threshold
    return env


def _recover(args) -> int:
    from policies.evaluate import EvalConfig, evaluate
    from policies.stats import headline

    policies = args.compare or args.policy
    monitor = _resolve_monitor(args, needed=any(p in ("rule", "learned") for p in policies))
    learned = args.learned
    if learned is None and "learned" in policies:
        from policies.env_config import DEFAULT_LEARNED

        if not DEFAULT_LEARNED.is_file():
            raise FileNotFoundError(f"the shipped learned policy {DEFAULT_LEARNED} is missing; pass --learned FILE")
        learned = DEFAULT_LEARNED
    cfg = EvalConfig(
        policies=policies,
        monitor=monitor,
        episodes=args.episodes,
        mix=args.mix,
        task=args.task,
        seed=args.seed,
        workers=args.workers,
        env_id=args.env,
        env=_env_overrides(args),
        learned=learned,
        rule=_rule_fields(args.rule),
        gifs=args.gifs if args.out is not None else 0,
        out=args.out,
        progress=not args.no_progress,
        backend=args.backend,
    )
    result = evaluate(cfg)
    from policies.report import summary_table, write_report

    print(summary_table(result))
    if args.out is not None:
        print(f"report: {write_report(args.out, result)}")
    if args.json:
        print(json.dumps(headline(result)))
    return 0


def _train_policy(args) -> int:
    from policies.training import TrainPolicyConfig, train_policy

    monitor = _resolve_monitor(args, needed=True)
    cfg = TrainPolicyConfig(
        out=args.out,
        monitor=monitor,
        episodes=args.episodes,
        mix=args.mix,
        task=args.task,
        seed=args.seed,
        workers=args.workers,
        env=_env_overrides(args),
        base=args.base,
        min_visits=args.min_visits,
        confidence=args.confidence,
        progress=not args.no_progress,
        backend=args.backend,
    )
    summary = train_policy(cfg)
    print(f"wrote {summary['out']}: {summary['states']} states from {args.episodes} episodes in {summary['seconds']} s")
    if args.json:
        print(json.dumps(summary))
    return 0
