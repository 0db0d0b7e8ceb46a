"""`fino-twin train | evaluate | calibrate | split | ensemble | ablate | export`: the monitor's subcommands.

`add_commands(subparsers)` registers them on the top-level parser's subparsers; each sets `func`, which
the entry point calls as `args.func(args)` (returns the exit status). Each handler parses its arguments
into a config dataclass and calls one importable function; torch is imported only inside the handlers,
so `fino-twin --help` stays fast. The options several subcommands share come from one parent parser,
`common_options`.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path

from monitor.features import HAND_VIEWS
from monitor.labels import MODALITIES, TABLE_TASKS, TASKS

_FORMATTER = argparse.ArgumentDefaultsHelpFormatter
_DATA_HELP = (
    "data folder: a fino-twin native data set (dataset.json + manifest.jsonl) or a FAILURE-layout "
    "folder (*_annotation.txt, rgb_imgs/, depth_imgs/, audio/); the kind is told from its contents"
)


def add_commands(subparsers) -> None:
    """Register train, evaluate, calibrate, split, ensemble, ablate and export on an argparse subparsers object."""
    p = subparsers.add_parser(
        "train",
        formatter_class=_FORMATTER,
        parents=[common_options(quiet=True)],
        help="train a FINO-Net failure monitor",
        description="Train FINO-Net (Adam, the learning rate cut when validation weighted F1 stalls, early "
        "stopping on it) on a 70/10/20 split "
        "stratified by action and label. Resumes when --out already holds an unfinished run.",
    )
    p.add_argument("--data", type=Path, required=True, help=_DATA_HELP)
    p.add_argument(
        "--task",
        choices=TASKS,
        required=True,
        help="detect: success/failure; classify: the 6 classes; cascade: failure type, trained on failures only",
    )
    p.add_argument(
        "--modalities", choices=MODALITIES, required=True, help="inputs of the network (rgbda = RGB-D + audio)"
    )
    p.add_argument(
        "--config",
        choices=("compact", "paper"),
        default="compact",
        help="compact: CPU-sized default; paper: the published network (GPU scale)",
    )
    p.add_argument("--epochs", type=int, default=40, help="most epochs to train")
    p.add_argument(
        "--out", type=Path, default=None, help="run folder (default runs/<task>-<modalities>-<config>-s<seed>)"
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the split, the initialisation and every epoch's sampling"
    )
    p.add_argument("--batch-size", type=int, default=8, help="sequences per optimizer step")
    p.add_argument("--lr", type=float, default=None, help="Adam learning rate (default 1e-3 compact, 1e-5 paper)")
    p.add_argument("--patience", type=int, default=10, help="early-stopping patience, epochs")
    p.add_argument("--min-epochs", type=int, default=10, help="never stop early before this many epochs")
    p.add_argument(
        "--lr-schedule",
        choices=("plateau", "cosine"),
        default="plateau",
        help="plateau: cut the rate when validation F1 stalls (--lr-patience, --lr-decay); cosine: "
        "anneal it to 1/100 over --epochs",
    )
    p.add_argument(
        "--lr-patience",
        type=int,
        default=4,
        help="epochs without a better validation F1 before the learning rate is cut",
    )
    p.add_argument("--lr-decay", type=float, default=0.5, help="factor of each learning-rate cut (1: constant)")
    p.add_argument(
        "--class-weights",
        choices=("none", "balanced"),
        default="none",
        help="balanced: weigh the loss by inverse class frequency (for an imbalanced task, e.g. detection)",
    )
    p.add_argument(
        "--prefixes",
        type=float,
        default=0.0,
        help="share of training items cut to a random first part of the execution and labelled "
        "with what had happened by the cut (0: whole executions, as the paper; 0.5 for a "
        "streaming monitor in the recovery loop)",
    )
    p.add_argument(
        "--anticipate",
        type=float,
        default=0.0,
        metavar="SECONDS",
        help="with --prefixes: label a cut item with a failure whose onset comes within this many "
        "seconds after the cut, so that the monitor warns before the failure happens",
    )
    p.add_argument(
        "--hand-view",
        choices=HAND_VIEWS,
        default="auto",
        help="read the window around the gripper beside the crop: auto (default) when the training data "
        "carries one (twin data does; real FAILURE data does not), on, or off (the crop alone)",
    )
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        metavar="CKPT",
        help="start from this checkpoint's weights and feature parameters (same --config and "
        "--modalities; e.g. fine-tune the shipped monitor with --anticipate, or on real FAILURE data whose "
        "annotations say only success/failure: a classifier then learns from p(success) alone)",
    )
    p.add_argument(
        "--no-calibrate",
        action="store_true",
        help="leave best.pt uncalibrated (by default its temperature is fitted on the validation split "
        "when training ends; see `fino-twin calibrate`)",
    )
    p.add_argument(
        "--split",
        type=Path,
        default=None,
        help="reuse this split.json (e.g. the detection run's, when training a cascade)",
    )
    p.add_argument("--cache", type=Path, default=None, help="feature cache folder (default <data>/.monitor_cache)")
    p.add_argument("--no-cache", action="store_true", help="decode recordings on every access instead of caching")
    p.add_argument("--workers", type=int, default=0, help="data-loading processes")
    p.set_defaults(func=_train)

    p = subparsers.add_parser(
        "evaluate",
        formatter_class=_FORMATTER,
        parents=[common_options(quiet=True, json_line=True)],
        help="evaluate a trained run on its test split",
        description="Write metrics.json (weighted precision/recall/F1, per-class report, confusion matrix, "
        "calibration, F1 against the fraction of the execution observed, mean +/- std over random "
        "frame samplings) and PNG plots into the run folder.",
    )
    p.add_argument("--run", type=Path, required=True, help="run folder (or a checkpoint file in one)")
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help=_DATA_HELP + "; default the run's training data; a folder holding none of the run's split "
        "is evaluated whole",
    )
    p.add_argument(
        "--split",
        type=Path,
        default=None,
        help="evaluate this split file's test part instead of the run's (e.g. another run's split.json, "
        "to compare monitors on the same recordings); refused when the run's split.json puts any "
        "of them in its training or validation part",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="folder for metrics.json and the plots (default: the run folder)"
    )
    p.add_argument(
        "--detector",
        type=Path,
        default=None,
        help="for a cascade run: the detection run that gates it; also reports the whole cascade",
    )
    p.add_argument("--samplings", type=int, default=50, help="random frame samplings per test recording")
    p.add_argument("--seed", type=int, default=0, help="seed of the random frame samplings")
    p.set_defaults(func=_evaluate)

    p = subparsers.add_parser(
        "calibrate",
        formatter_class=_FORMATTER,
        parents=[common_options(json_line=True)],
        help="fit a trained run's temperature on its validation split",
        description="Temperature scaling: fit the one scalar that divides the checkpoint's logits so that its "
        "probabilities match its accuracy on the run's validation split (minimum negative "
        "log-likelihood), and write it into the checkpoint. The argmax, hence every F1, is unchanged; "
        "the probabilities the recovery loop acts on become calibrated. `train` does this itself "
        "when it ends.",
    )
    p.add_argument(
        "--run", type=Path, required=True, help="run folder (or a checkpoint file in one); rewritten in place"
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help=_DATA_HELP + "; default the run's training data (it must hold the run's validation split)",
    )
    p.add_argument(
        "--cuts",
        type=float,
        nargs="*",
        default=None,
        help="fractions of the execution at which validation recordings are also cut and labelled with "
        "what had happened by then (default 0.25 0.5 0.75 for a run trained with --prefixes, "
        "none otherwise)",
    )
    p.set_defaults(func=_calibrate)

    p = subparsers.add_parser(
        "split",
        formatter_class=_FORMATTER,
        parents=[common_options(torch_options=False, json_line=True)],
        help="write a train/val/test split file for train --split",
        description="Deal the recordings of a data folder 70/10/20 into train/validation/test, stratified by "
        "action and label, and write the split file that `train --split` takes. With --extend, "
        "every recording of that split stays in its part and only the recordings it does not "
        "name are dealt (e.g. after `generate` has grown the data set): a model trained on the "
        "old split has seen none of the new test part.",
    )
    p.add_argument("--data", type=Path, required=True, help=_DATA_HELP)
    p.add_argument("--out", type=Path, required=True, help="split file to write (must not exist)")
    p.add_argument(
        "--extend",
        type=Path,
        default=None,
        metavar="SPLIT",
        help="a split file (e.g. a run's split.json) to keep and extend with the new recordings",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the shuffle within each (action, label) stratum")
    p.set_defaults(func=_split)

    p = subparsers.add_parser(
        "ensemble",
        formatter_class=_FORMATTER,
        parents=[common_options()],
        help="combine trained runs into one monitor that averages them",
        description="Write a run folder whose checkpoint holds the networks of several runs of one config, task "
        "and split (e.g. other --seed or --lr-schedule) and predicts the mean of their probabilities. "
        "evaluate, calibrate, export and `recover --monitor` take it like any run.",
    )
    p.add_argument(
        "--runs",
        type=Path,
        nargs="+",
        required=True,
        help="two or more run folders (or checkpoint files in them) trained on the same split",
    )
    p.add_argument("--out", type=Path, required=True, help="the ensemble's run folder")
    p.add_argument(
        "--no-calibrate",
        action="store_true",
        help="leave the ensemble's own temperature at 1 (each member keeps its own)",
    )
    p.set_defaults(func=_ensemble)

    p = subparsers.add_parser(
        "ablate",
        formatter_class=_FORMATTER,
        parents=[common_options(quiet=True)],
        help="the paper's Table III: five modality variants x two tasks",
        description="Train and evaluate FINO-Net-RGB, -D, -RGB-D, -A and -RGB-D-A for detection and "
        "classification on one shared split, add the majority-class and MFCC-statistics SVM "
        "baselines, and write table3.md and table3.json beside the paper's numbers.",
    )
    p.add_argument("--data", type=Path, required=True, help=_DATA_HELP)
    p.add_argument("--out", type=Path, default=Path("runs/ablate"), help="folder of the runs and the table")
    p.add_argument("--epochs", type=int, default=40, help="most epochs per variant")
    p.add_argument("--config", choices=("compact", "paper"), default="compact", help="model preset of every variant")
    p.add_argument("--seed", type=int, default=0, help="seed of the split, the runs and the evaluations")
    p.add_argument("--patience", type=int, default=10, help="early-stopping patience, epochs")
    p.add_argument("--samplings", type=int, default=50, help="random frame samplings in each evaluation")
    p.add_argument(
        "--modalities",
        type=choice_list(MODALITIES, "variant"),
        default=",".join(MODALITIES),
        help="comma-separated variants to train (all five for the full table)",
    )
    p.add_argument(
        "--tasks",
        type=choice_list(TABLE_TASKS, "task"),
        default=",".join(TABLE_TASKS),
        help="comma-separated tasks to train each variant for",
    )
    p.add_argument(
        "--class-weights",
        choices=("none", "balanced"),
        default="balanced",
        help="loss weighting of every variant (without it a detector settles on the majority)",
    )
    p.set_defaults(func=_ablate)

    p = subparsers.add_parser(
        "export",
        formatter_class=_FORMATTER,
        help="export a trained run to ONNX (checked with onnxruntime)",
        description="Export the run's best checkpoint to ONNX and compare onnxruntime's output with PyTorch's.",
    )
    p.add_argument("--run", type=Path, required=True, help="run folder (or a checkpoint file in one)")
    p.add_argument("--out", type=Path, default=None, help="ONNX file (default <run>/model.onnx)")
    p.set_defaults(func=_export)


def common_options(
    *, torch_options: bool = True, quiet: bool = False, json_line: bool = False
) -> argparse.ArgumentParser:
    """A parent parser (`add_parser(..., parents=[common_options(...)])`) of the options that subcommands share,
    one name, default and help text each: --threads and --device (torch_options), --quiet, --json."""
    parent = argparse.ArgumentParser(add_help=False)
    if torch_options:
        parent.add_argument("--threads", type=int, default=None, help="torch CPU threads (None: torch's default)")
        parent.add_argument(
            "--device", default="auto", help="torch device: auto (CUDA if available), cpu, cuda, cuda:1, ..."
        )
    if quiet:
        parent.add_argument("--quiet", action="store_true", help="no progress bars or per-epoch lines")
    if json_line:
        parent.add_argument(
            "--json", action="store_true", help="end with the result as one JSON object on the last line"
        )
    return parent


def choice_list(valid: tuple[str, ...], what: str):
    """An argparse type: a comma-separated list of names from `valid`, each unknown one named."""

    def parse(value: str) -> tuple[str, ...]:
        names = tuple(v.strip() for v in value.split(",") if v.strip())
        unknown = [n for n in names if n not in valid]
        if unknown or not names:
            raise argparse.ArgumentTypeError(
                f"unknown {what} {', '.join(unknown) or repr(value)}; valid: {', '.join(valid)}"
            )
        return names

    return parse


def _train(args: argparse.Namespace) -> int:
    from monitor.train import TrainConfig, train

    run = train(
        TrainConfig(
            data=args.data,
            task=args.task,
            modalities=args.modalities,
            config=args.config,
            epochs=args.epochs,
            out=args.out,
            seed=args.seed,
            batch_size=args.batch_size,
            lr=args.lr,
            patience=args.patience,
            min_epochs=args.min_epochs,
            lr_schedule=args.lr_schedule,
            lr_patience=args.lr_patience,
            lr_decay=args.lr_decay,
            class_weights=args.class_weights,
            prefixes=args.prefixes,
            anticipation_s=args.anticipate,
            hand_view=args.hand_view,
            init=args.init,
            calibrate=not args.no_calibrate,
            split=args.split,
            cache=args.cache,
            use_cache=not args.no_cache,
            threads=args.threads,
            workers=args.workers,
            device=args.device,
            progress=not args.quiet,
        )
    )
    print(f"run: {run}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from monitor.evaluate import EvalConfig, evaluate, print_summary

    cfg = EvalConfig(
        run=args.run,
        data=args.data,
        split=args.split,
        out=args.out,
        detector=args.detector,
        samplings=args.samplings,
        seed=args.seed,
        threads=args.threads,
        device=args.device,
        progress=not args.quiet,
    )
    metrics = evaluate(**asdict(cfg))
    print_summary(metrics)
    if args.json:
        print(json.dumps(metrics))
    return 0


def _calibrate(args: argparse.Namespace) -> int:
    from monitor.calibrate import CalibrateConfig, calibrate, describe

    cfg = CalibrateConfig(
        run=args.run,
        data=args.data,
        cuts=None if args.cuts is None else tuple(args.cuts),
        threads=args.threads,
        device=args.device,
    )
    fit = calibrate(**asdict(cfg))
    print(describe(fit))
    if args.json:
        print(json.dumps(fit))
    return 0


def _split(args: argparse.Namespace) -> int:
    from monitor.splits import write_split

    split, dealt = write_split(args.data, args.out, seed=args.seed, extend=args.extend)
    counts: dict = {name: len(ids) for name, ids in split.items()}
    if args.extend is not None:
        counts["added"] = {name: len(ids) for name, ids in dealt.items()}
    print(
        f"{args.out}: "
        + ", ".join(
            f"{name} {counts[name]}" + (f" (+{counts['added'][name]})" if args.extend else "") for name in split
        )
    )
    if args.json:
        print(json.dumps(counts))
    return 0


def _ensemble(args: argparse.Namespace) -> int:
    from monitor.calibrate import describe
    from monitor.checkpoint import load_checkpoint
    from monitor.ensemble import EnsembleConfig, build_ensemble

    cfg = EnsembleConfig(
        runs=tuple(args.runs), out=args.out, calibrate=not args.no_calibrate, threads=args.threads, device=args.device
    )
    out = build_ensemble(**asdict(cfg))
    ckpt = load_checkpoint(out / "best.pt")
    print(f"ensemble of {len(ckpt.model.members)} networks: {out / 'best.pt'}")
    if "calibration" in ckpt.extra:
        print(f"calibrated: {describe(ckpt.extra['calibration'])}")
    return 0


def _ablate(args: argparse.Namespace) -> int:
    from monitor.ablate import AblateConfig, ablate

    ablate(
        AblateConfig(
            data=args.data,
            out=args.out,
            epochs=args.epochs,
            config=args.config,
            seed=args.seed,
            patience=args.patience,
            samplings=args.samplings,
            modalities=args.modalities,
            tasks=args.tasks,
            class_weights=args.class_weights,
            threads=args.threads,
            device=args.device,
            progress=not args.quiet,
        )
    )
    return 0


def _export(args: argparse.Namespace) -> int:
    from monitor.export import check_onnx, export_onnx
    from monitor.runs import resolve_run

    run_dir, ckpt = resolve_run(args.run)
    out = export_onnx(ckpt, args.out or run_dir / "model.onnx")
    diff = check_onnx(ckpt, out)
    print(f"exported {ckpt} -> {out}; max |onnxruntime - torch| = {diff:.2e}")
    return 0
