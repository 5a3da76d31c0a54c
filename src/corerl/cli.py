"""``corerl`` command line: tasks, methods, train, eval. Flags are generated from the config dataclasses."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from datetime import datetime
from pathlib import Path

from corerl.config import PRESETS, SACConfig, TrainConfig, apply_overrides, field_docs, preset
from corerl.errors import CorerlError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        sys.stderr.write(f"corerl: error: {message}\n")
        raise SystemExit(2)


def _add_config_flags(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(f.type) or f.name == "sac":
            continue
        flag = f"--{prefix}{f.name.replace('_', '-')}"
        default = getattr(cls(), f.name)
        kind = type(default)
        if kind is bool:
            parser.add_argument(
                flag,
                dest=prefix + f.name,
                action=argparse.BooleanOptionalAction,
                default=None,
                help=f"{docs.get(f.name, '')} (default: {default})",
            )
        else:
            parser.add_argument(
                flag,
                dest=prefix + f.name,
                type=kind,
                default=None,
                metavar=kind.__name__.upper(),
                help=f"{docs.get(f.name, '')} (default: {default})",
            )


def _overrides(args: argparse.Namespace) -> dict:
    train, sac = {}, {}
    for key, value in vars(args).items():
        if value is None:
            continue
        if key.startswith("sac."):
            sac[key[4:]] = value
        elif key in {f.name for f in dataclasses.fields(TrainConfig)}:
            train[key] = value
    if sac:
        train["sac"] = sac
    return train


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="corerl", description="CoRe and its baselines: preference-aligned RL on MetaWorld.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("tasks", help="list the tasks")
    sub.add_parser("methods", help="list the methods")
    train = sub.add_parser("train", help="train a policy", formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    train.add_argument("--preset", default="metaworld", choices=list(PRESETS), help="named settings to start from")
    train.add_argument(
        "--out", type=Path, default=None, help="run folder (default: runs/<task>_<method>_s<seed>_<time>)"
    )
    train.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue the run in RUN_DIR from its last checkpoint (other flags are ignored)",
    )
    _add_config_flags(train, TrainConfig)
    group = train.add_argument_group("SAC")
    _add_config_flags(group, SACConfig, prefix="sac.")
    evaluate = sub.add_parser("eval", help="evaluate a run's final policy and write a video")
    evaluate.add_argument("run_dir", type=Path)
    evaluate.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    return parser


def _cmd_tasks() -> None:
    from corerl.tasks import task_names, task_spec

    for name in task_names():
        spec = task_spec(name)
        print(f"{name:26s} {spec.title:13s} {spec.description}")


def _cmd_methods() -> None:
    from corerl.methods import get_method, method_names

    for name in method_names():
        m = get_method(name)
        print(f"{name:12s} {m.paper_row:12s} {m.description}")


def _cmd_train(args: argparse.Namespace) -> None:
    from corerl.methods import get_method
    from corerl.tasks import task_spec
    from corerl.train import Trainer, load_run_config

    if args.resume is not None:
        config = load_run_config(args.resume)
        trainer = Trainer(config, args.resume, resume=True)
        print(f"resuming {args.resume} at step {trainer.step}", file=sys.stderr)
    else:
        config = apply_overrides(preset(args.preset), _overrides(args))
        task_spec(config.task)
        get_method(config.method)
        out = args.out or Path("runs") / (
            f"{config.task.replace('/', '-')}_{config.method}_s{config.seed}_{datetime.now():%Y%m%d-%H%M%S}"
        )
        trainer = Trainer(config, out)
        print(f"run folder: {out}", file=sys.stderr)
    summary = trainer.run()
    print(json.dumps({k: v for k, v in summary.items() if k != "eval_curve"}, indent=2))


def _cmd_eval(args: argparse.Namespace) -> None:
    from corerl.train import Trainer, load_run_config
    from corerl.video import write_mp4

    config = dataclasses.replace(load_run_config(args.run_dir), tensorboard=False, progress_bar=False)
    trainer = Trainer(config, args.run_dir, resume=True)
    success, ret = trainer.evaluate(args.episodes, video_size=config.video_size)
    video = write_mp4(args.run_dir / "videos" / f"eval_step{trainer.step}.mp4", trainer.last_video)
    result = {
        "run": str(args.run_dir),
        "step": trainer.step,
        "episodes": args.episodes,
        "success_rate": success,
        "mean_return": ret,
        "video": str(video),
    }
    (args.run_dir / f"eval_step{trainer.step}.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``corerl`` console script."""
    args = _build_parser().parse_args(argv)
    try:
        {
            "tasks": lambda: _cmd_tasks(),
            "methods": lambda: _cmd_methods(),
            "train": lambda: _cmd_train(args),
            "eval": lambda: _cmd_eval(args),
        }[args.command]()
    except CorerlError as err:
        sys.stderr.write(f"corerl: error: {err}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("corerl: interrupted; resume with --resume RUN_DIR (continues from the last checkpoint)\n")
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
