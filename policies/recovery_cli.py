"""`fino-twin recover | train-policy`: closed-loop episodes with a recovery policy, and the learned policy.

`add_commands(subparsers)` registers them; each handler parses its arguments into a config dataclass and calls
one importable function (`policies.evaluate.evaluate`, `policies.training.train_policy`). The simulator and
torch are imported inside the handlers, so `fino-twin --help` stays fast.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from monitor.cli import common_options
from policies import ALGOS, ENV_IDS, LEARNED_BASES, TASKS
from policies import POLICIES as POLICY_NAMES

_FORMATTER = argparse.ArgumentDefaultsHelpFormatter
_NAMES = ", ".join(n if n != "ppo" else "ppo:FILE" for n in POLICY_NAMES)


def _policy_list(value: str) -> tuple[str, ...]:
    """Comma-separated policy names; PPO is named with its checkpoint, ppo:FILE."""
    tokens = tuple(v.strip() for v in value.split(",") if v.strip())
    for token in tokens or (value,):
        name, colon, path = token.partition(":")
        if name not in POLICY_NAMES or (name == "ppo") != bool(colon and path):
            hint = " (PPO is named with its checkpoint: ppo:FILE)" if name == "ppo" else ""
            raise argparse.ArgumentTypeError(f"unknown policy {token!r}{hint}; valid: {_NAMES}")
    if sum(t.startswith("ppo:") for t in tokens) > 1:
        raise argparse.ArgumentTypeError(f"{value!r}: one PPO checkpoint per run")
    return tokens


def _split_ppo(tokens: tuple[str, ...]) -> tuple[tuple[str, ...], Path | None]:
    """(policy names, the PPO checkpoint or None) of parsed --policy / --compare tokens."""
    ppo = next((Path(t.partition(":")[2]) for t in tokens if t.startswith("ppo:")), None)
    return tuple(t.partition(":")[0] for t in tokens), ppo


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
        type=_floats,
        default=None,
        metavar="S[,S...]",
        help="decision interval, s of simulated time (default: EnvConfig's); several (0.1,0.25,0.5) sweep them "
        "on the same episodes, a report for each setting and damage against interval drawn (sweep.md)",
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
    p.add_argument(
        "--verdict",
        choices=("sampled", "incremental"),
        default="sampled",
        help="how the monitor decides: sampled, the paper's decision (8 frames sampled over the execution); "
        "incremental, its recurrent state carried frame to frame (a fraction of the cost: decisions at camera rate)",
    )
    _add_switch(
        p,
        "--reflex",
        "on: the reflex beneath the policy (joint torques and the microphone against thresholds calibrated on "
        "nominal runs; a trigger stops the arm on the emergency limits and backs it off)",
    )
    p.add_argument(
        "--reflex-calibration",
        type=Path,
        default=None,
        metavar="FILE",
        help="the reflex's thresholds (fino-twin calibrate-reflex; default: the shipped ones)",
    )
    _add_switch(
        p,
        "--corrective",
        "on: corrective retries (the action carries a correction of the last plan; the rule and the oracle move a "
        "missed grasp or push onto the object as the head camera saw it, lower a push that tipped its object)",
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
    group.add_argument("--policy", type=_policy_list, metavar="NAME", help=f"one of: {_NAMES}")
    group.add_argument(
        "--compare",
        type=_policy_list,
        metavar="A,B,...",
        help="comma-separated policies, each run on the same episodes (e.g. open_loop,rule,oracle or "
        "rule,ppo:runs/ppo/last.zip)",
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
        help="learn the recovery policy (a Monte Carlo table, or PPO)",
        description="--algo table: every-visit Monte Carlo control of a tabular action-value function on the "
        "recovery env, with the monitor in the loop and epsilon-greedy exploration; writes the table as JSON. "
        "--algo ppo: stable-baselines3's PPO (the [rl] extra) on the state observation over --workers "
        "SubprocVecEnv workers, optionally warm-started by cloning the rule policy; writes a run folder "
        "(last.zip, checkpoints/, monitor CSVs, learning_curve.png) and resumes from it. "
        "Its episodes have other seeds than recover's default ones.",
    )
    p.add_argument(
        "--out", type=Path, required=True, help="table: the policy file to write (JSON); ppo: the run folder"
    )
    p.add_argument("--algo", choices=ALGOS, default="table", help="how the policy is learned")
    p.add_argument("--steps", type=int, default=50_000, help="ppo: env steps (decisions) to train to")
    p.add_argument(
        "--bc-episodes",
        type=int,
        default=0,
        metavar="N",
        help="ppo: rule-policy episodes cloned into the network before PPO starts (0: none)",
    )
    p.add_argument(
        "--checkpoint-every", type=int, default=10_000, metavar="STEPS", help="ppo: env steps between kept checkpoints"
    )
    p.add_argument("--n-steps", type=int, default=256, metavar="N", help="ppo: decisions per worker between updates")
    p.add_argument("--batch-size", type=int, default=128, metavar="N", help="ppo: minibatch of each update")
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


def _floats(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a comma-separated list of seconds") from None
    return values


def _add_switch(p, flag: str, on: str) -> None:
    """An off|on|off,on option: `on` says what on does; off,on sweeps both as --interval does."""
    p.add_argument(
        flag,
        type=_switch_settings,
        default=("off",),
        metavar="off|on|off,on",
        help=f"{on}; off,on: both, swept as --interval is",
    )


def _switch_settings(text: str) -> tuple[str, ...]:
    values = tuple(text.split(","))
    if not values or any(v not in ("off", "on") for v in values) or len(set(values)) < len(values):
        raise argparse.ArgumentTypeError(f"{text!r}: expected off, on or off,on")
    return values


def _settings(args) -> list[dict]:
    """Every (interval, reflex, corrective) setting asked for: one, or the grid of a sweep."""
    intervals = args.interval or (None,)
    return [
        {"interval": i, "reflex": r, "corrective": c} for c in args.corrective for r in args.reflex for i in intervals
    ]


def _one_setting(args) -> dict:
    """The one (interval, reflex, corrective) setting a training runs at; a sweep is refused."""
    settings = _settings(args)
    if len(settings) > 1:
        raise ValueError(
            "train-policy learns at one setting: give one --interval, one --reflex and one --corrective "
            "(a sweep is for recover)"
        )
    if settings[0]["corrective"] == "on":
        raise ValueError(
            "train-policy's learners choose continue, stop or retry, not a correction: train without --corrective"
        )
    return settings[0]


def _env_overrides(args, setting: dict) -> dict:
    env = {"sensors": args.sensors, "reflex": setting["reflex"] == "on", "corrective": setting["corrective"] == "on"}
    if args.verdict != "sampled":
        env["monitor_verdict"] = args.verdict
    if args.reflex_calibration is not None:
        env["reflex_calibration"] = str(args.reflex_calibration)
    if args.fault_persist is not None:
        env["fault_persist_prob"] = args.fault_persist
    if setting["interval"] is not None:
        env["decision_interval_s"] = setting["interval"]
    if args.detect_threshold is not None:
        env["detect_threshold"] = args.detect_threshold
    return env


def _recover(args) -> int:
    from policies.evaluate import EvalConfig, evaluate
    from policies.stats import headline

    policies, ppo = _split_ppo(args.compare or args.policy)
    monitor = _resolve_monitor(args, needed=any(p in ("rule", "learned") for p in policies))
    learned = args.learned
    if learned is None and "learned" in policies:
        from policies.env_config import DEFAULT_LEARNED

        if not DEFAULT_LEARNED.is_file():
            raise FileNotFoundError(f"the shipped learned policy {DEFAULT_LEARNED} is missing; pass --learned FILE")
        learned = DEFAULT_LEARNED
    from policies.env_config import env_config
    from policies.report import summary_table, write_report, write_sweep

    settings = _settings(args)
    for setting in settings:  # a bad interval is refused before any episode runs
        env_config(**_env_overrides(args, setting))
    sweep = len(settings) > 1
    results = []
    for setting in settings:
        out = args.out
        if sweep and out is not None:
            out = Path(out) / _setting_name(setting)
        cfg = EvalConfig(
            policies=policies,
            monitor=monitor,
            episodes=args.episodes,
            mix=args.mix,
            task=args.task,
            seed=args.seed,
            workers=args.workers,
            env_id=args.env,
            env=_env_overrides(args, setting),
            learned=learned,
            ppo=ppo,
            rule=_rule_fields(args.rule),
            gifs=args.gifs if out is not None else 0,
            out=out,
            progress=not args.no_progress,
            backend=args.backend,
        )
        result = evaluate(cfg)
        results.append((setting, result))
        if sweep:
            print(f"\n{_setting_name(setting)}:")
        print(summary_table(result))
        if out is not None:
            print(f"report: {write_report(out, result)}")
    if sweep and args.out is not None:
        print(f"sweep: {write_sweep(args.out, results)}")
    if args.json:
        if sweep:
            print(json.dumps({"sweep": [{**setting, **headline(result)} for setting, result in results]}))
        else:
            print(json.dumps(headline(results[0][1])))
    return 0


def _setting_name(setting: dict) -> str:
    interval = "default" if setting["interval"] is None else f"{setting['interval']:g}s"
    return f"interval-{interval}-reflex-{setting['reflex']}-corrective-{setting['corrective']}"


def _train_policy(args) -> int:
    monitor = _resolve_monitor(args, needed=args.algo == "table")  # PPO may learn blind (--monitor none)
    if args.algo == "ppo":
        return _train_ppo(args, monitor)
    from policies.training import TrainPolicyConfig, train_policy

    cfg = TrainPolicyConfig(
        out=args.out,
        monitor=monitor,
        episodes=args.episodes,
        mix=args.mix,
        task=args.task,
        seed=args.seed,
        workers=args.workers,
        env=_env_overrides(args, _one_setting(args)),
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


def _train_ppo(args, monitor: Path) -> int:
    if args.backend != "process":
        raise ValueError("train-policy --algo ppo runs its workers as SubprocVecEnv processes: --backend process")
    from policies.ppo import PPOConfig, train_ppo

    cfg = PPOConfig(
        out=args.out,
        monitor=monitor,
        steps=args.steps,
        workers=args.workers or 2,
        seed=args.seed,
        mix=args.mix,
        task=args.task,
        env=_env_overrides(args, _one_setting(args)),
        bc_episodes=args.bc_episodes,
        checkpoint_every=args.checkpoint_every,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        progress=not args.no_progress,
    )
    summary = train_ppo(cfg)
    print(
        f"wrote {summary['out']}: {summary['steps']} steps, {summary['episodes']} episodes in {summary['seconds']} s; "
        f"last 100 episodes {summary['last_100']}; learning curve {summary['plot']}"
    )
    if args.json:
        print(json.dumps(summary))
    return 0
