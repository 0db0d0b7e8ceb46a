"""The twin's subcommands: `act` (one action), `demo` (one of each, the outcome table), `generate` (a data
set), `show` (an episode's contact sheet), `export-failure` (a data set in the real FAILURE layout) and
`calibrate-reflex` (the reflex's thresholds from nominal runs)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from twin.labels import ACTIONS


class _ActionChoice(argparse.Action):
    """`--action` with an error that lists the valid actions (argparse's own is terse)."""

    def __call__(self, parser, namespace, value, option_string=None):
        if value not in ACTIONS:
            parser.error(f"unknown action {value!r}; valid actions: {', '.join(ACTIONS)}")
        setattr(namespace, self.dest, value)


def add_commands(sub: argparse._SubParsersAction) -> None:
    act = sub.add_parser(
        "act",
        help="run one action in the twin and print its outcome",
        description="Sample a seeded scene, let Baxter execute one scripted action and judge its outcome "
        "from the simulation state.",
    )
    act.add_argument(
        "--action", required=True, action=_ActionChoice, metavar="ACTION", help=f"one of: {', '.join(ACTIONS)}"
    )
    act.add_argument("--seed", type=int, default=0, help="scene and execution seed (default 0)")
    act.add_argument("--gui", action="store_true", help="watch it in the PyBullet GUI")
    act.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    act.set_defaults(func=_act)

    demo = sub.add_parser(
        "demo",
        help="one episode of each action, headless, and the outcome table",
        description="Run each of the five actions once (seeds --seed ...) and print the outcome table.",
    )
    demo.add_argument("--seed", type=int, default=0, help="first seed (default 0)")
    demo.add_argument("--json", action="store_true", help="print one JSON object per action")
    demo.set_defaults(func=_demo)
    _add_data_commands(sub)


def _action(value: str) -> str:
    if value not in ACTIONS:
        raise argparse.ArgumentTypeError(f"unknown action {value!r}; valid actions: {', '.join(ACTIONS)}")
    return value


def _add_data_commands(sub: argparse._SubParsersAction) -> None:
    gen = sub.add_parser(
        "generate",
        help="generate a labelled episode data set (resumable)",
        description="Record N episodes (RGB-D frames, audio, joint states, label, onset, cause, seed, config) "
        "in parallel into the native format (docs/native-format.md). The plan is fixed by "
        "--mix, --actions and --seed: re-running the same command resumes (finished episodes are "
        "kept, missing or corrupt ones made again, nothing duplicated) and a larger --episodes "
        "extends the data set. Ctrl-C keeps every finished episode. With --json the last line "
        "printed is one JSON object: out, episodes, new, counts (action/label), agreement "
        "(intended x label), seconds, errors. An episode whose recording fails is reported and listed "
        "under errors without ending the run. Exit status: 0, 130 after Ctrl-C, 2 for a bad argument "
        "or an unusable output folder.",
    )
    gen.add_argument("--out", type=Path, required=True, help="data set folder (created, or resumed)")
    gen.add_argument("--episodes", type=int, required=True, help="episodes in the plan")
    gen.add_argument(
        "--mix",
        choices=("paper", "balanced"),
        default="paper",
        help="paper (default): Table II's proportions of (action, label); balanced: every pair of Table II equally",
    )
    gen.add_argument(
        "--actions",
        nargs="+",
        type=_action,
        default=list(ACTIONS),
        metavar="ACTION",
        help=f"actions to draw from (default all): {', '.join(ACTIONS)}",
    )
    gen.add_argument("--seed", type=int, default=0, help="plan seed, default 0 (episode i gets seed SEED*1000000+i)")
    gen.add_argument("--workers", type=int, default=None, help="parallel workers (default: the number of CPUs)")
    gen.add_argument(
        "--backend",
        choices=("process", "ray"),
        default="process",
        help="process (default): local worker processes; ray: Ray tasks (local, or the cluster at $RAY_ADDRESS)",
    )
    gen.add_argument(
        "--format",
        choices=("native", "failure"),
        default="native",
        help="native (default); failure: also export the FAILURE layout to OUT/failure",
    )
    gen.add_argument(
        "--domain",
        type=Path,
        default=None,
        help="JSON/TOML file overriding domain-randomisation ranges (twin.domain.DomainConfig fields)",
    )
    gen.add_argument(
        "--camera-size",
        type=int,
        default=None,
        metavar="PX",
        help="stored frame size of the FINO-Net crop, px square (default: the sensors' 64; 224 = paper)",
    )
    gen.add_argument("--json", action="store_true", help="end with the summary as one JSON line")
    gen.add_argument("--no-progress", action="store_true", help="no progress bar")
    gen.set_defaults(func=_generate)

    show = sub.add_parser(
        "show",
        help="contact sheet PNG (and GIF/MP4) of one episode",
        description="Draw an episode: colour and depth frames across the execution with their time and phase, "
        "the audio waveform and spectrogram with phase bands and the failure onset, the label.",
    )
    show.add_argument("episode", type=Path, help="an episode .npz, or a data set folder (then give ID)")
    show.add_argument("id", nargs="?", default=None, help="episode id, when EPISODE is a data set folder")
    show.add_argument("--out", type=Path, default=None, help="PNG to write (default: <episode id>.png here)")
    show.add_argument("--gif", type=Path, default=None, help="also write an animated GIF of the frames")
    show.add_argument("--mp4", type=Path, default=None, help="also write an MP4 of the frames")
    show.add_argument("--frames", type=int, default=8, help="frames on the contact sheet (default 8)")
    show.add_argument(
        "--real",
        type=Path,
        default=None,
        metavar="DIR",
        help="a FAILURE-layout folder: also write OUT-vs-real.png, the episode's frames over those of a real "
        "recording of the same action, in the same crop at the same pixel size",
    )
    show.add_argument("--real-id", default=None, metavar="ID", help="that recording (default: the action's first)")
    show.set_defaults(func=_show)

    export = sub.add_parser(
        "export-failure",
        help="write a data set in the real FAILURE layout",
        description="Export a native data set to rgb_imgs/, depth_imgs/ (uint16 mm TIFF), audio/ (16 kHz wav) and "
        "<action>_annotation.txt (name,label,type,start), with 640x480 frames holding the crop in place, "
        "so that tools written for the real FAILURE data read it unchanged. Unchanged recordings "
        "are skipped when re-exporting.",
    )
    export.add_argument("--data", type=Path, required=True, help="native data set folder")
    export.add_argument("--out", type=Path, required=True, help="FAILURE-layout folder to write")
    export.set_defaults(func=_export_failure)

    reflex = sub.add_parser(
        "calibrate-reflex",
        help="calibrate the reflex's thresholds on nominal runs",
        description="Run nominal executions of the five actions in turn (the domain randomised as in the recovery "
        "env, the microphone listening) with the reflex watching only, and write its thresholds: per action "
        "and (phase, motion, signal), the largest torque residual and microphone onset reached by a run that "
        "went as planned (the oracle's judgement), times the margin. The recovery env's reflex (EnvConfig.reflex, recover --reflex on) reads the file.",
    )
    reflex.add_argument("--out", type=Path, required=True, help="thresholds file to write (JSON)")
    reflex.add_argument("--episodes", type=int, default=300, help="nominal runs, shared by the actions (default 300)")
    reflex.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    reflex.add_argument("--seed", type=int, default=0, help="seed of the runs' scenes and sensor noise (default 0)")
    reflex.add_argument("--margin", type=float, default=1.25, help="threshold = largest nominal value x this")
    reflex.add_argument("--torque-noise", type=float, default=0.3, help="torque sensors' noise std, N m")
    reflex.add_argument("--no-progress", action="store_true", help="no progress bar")
    reflex.set_defaults(func=_calibrate_reflex)


def _generate(args: argparse.Namespace) -> int:
    from twin.generate import GenerateConfig, generate

    cfg = GenerateConfig(
        out=args.out,
        episodes=args.episodes,
        mix=args.mix,
        actions=tuple(args.actions),
        seed=args.seed,
        workers=args.workers,
        backend=args.backend,
        format=args.format,
        domain=args.domain,
        camera_size=args.camera_size,
        progress=not args.no_progress,
    )
    summary = generate(cfg)
    print(json.dumps(summary) if args.json else format_summary(summary))
    return 130 if summary["interrupted"] else 0


def format_summary(summary: dict) -> str:
    lines = [f"{summary['out']}: {summary['episodes']} episodes ({summary['new']} new) in {summary['seconds']:.1f} s"]
    lines += [f"  {key:<30} {n:>6}" for key, n in summary["counts"].items()]
    labels = sorted({label for row in summary["agreement"].values() for label in row})
    if labels:
        lines.append("oracle agreement (rows: intended, columns: label)")
        lines.append(" " * 12 + "".join(f"{label:>10}" for label in labels))
        for intended, row in summary["agreement"].items():
            lines.append(f"{intended:<12}" + "".join(f"{row.get(label, 0):>10}" for label in labels))
    for error in summary["errors"]:
        lines.append(f"failed: {error['id']}: {error['error']}")
    if summary.get("failure_export"):
        lines.append(f"FAILURE layout: {summary['failure_export']}")
    if summary["interrupted"]:
        lines.append("interrupted: re-run the same command to finish")
    return "\n".join(lines)


def _show(args: argparse.Namespace) -> int:
    from twin.show import load_episode, show

    episode = load_episode(args.episode, args.id)
    out = args.out or Path(f"{episode.id}.png")
    written = show(episode, out, gif=args.gif, mp4=args.mp4, frames=args.frames)
    if args.real is not None:
        from twin.real_frames import compare_with_real

        real_png = out.with_name(f"{out.stem}-vs-real.png")
        written["real"] = str(compare_with_real(episode, args.real, real_png, args.real_id))
    print(" ".join(written.values()))
    return 0


def _calibrate_reflex(args: argparse.Namespace) -> int:
    from twin.reflex import ReflexConfig
    from twin.reflex_calibration import CalibrationConfig, calibrate

    reflex = ReflexConfig(margin=args.margin, torque_noise_nm=args.torque_noise)
    config = CalibrationConfig(args.episodes, args.seed, args.workers, reflex, progress=not args.no_progress)
    thresholds = calibrate(config)
    thresholds.save(args.out)
    print(json.dumps({"out": str(args.out), "runs": thresholds.runs, "discarded": thresholds.discarded}))
    return 0


def _export_failure(args: argparse.Namespace) -> int:
    from twin.export import export_failure

    result = export_failure(args.data, args.out)
    print(json.dumps(result))
    return 0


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
        lines.append(
            f"{r['action']:<17} {r['seed']:>5} {outcome:<9} {r['duration_s']:>10.2f} "
            f"{r['tracking_max_mm']:>8.1f}  {r['detail']}"
        )
    return "\n".join(lines)
