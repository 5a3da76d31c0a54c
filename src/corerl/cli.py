"""``corerl`` command line: tasks, methods, train, eval. Flags are generated from the config dataclasses."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from datetime import datetime
from pathlib import Path

from corerl.config import (
    PRESETS,
    FormalConfig,
    ResidualConfig,
    TeacherConfig,
    TrainConfig,
    apply_overrides,
    field_docs,
    preset,
)
from corerl.errors import ConfigError, CorerlError


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        sys.stderr.write(f"corerl: error: {message}\n")
        raise SystemExit(2)


def _add_config_flags(parser: argparse.ArgumentParser, cls: type, prefix: str = "") -> None:
    """One flag per dataclass field (``--a.b-c`` for nested ones); dests are the dotted field paths."""
    docs = field_docs(cls)
    nested = []
    for f in dataclasses.fields(cls):
        default = getattr(cls(), f.name)
        if dataclasses.is_dataclass(default):
            nested.append((f.name, type(default)))
            continue
        flag = f"--{prefix.replace('_', '-')}{f.name.replace('_', '-')}"
        help_text = f"{docs.get(f.name, '')} (default: {default})".replace("%", "%%")
        if isinstance(default, bool):
            parser.add_argument(
                flag, dest=prefix + f.name, action=argparse.BooleanOptionalAction, default=None, help=help_text
            )
        else:
            kind = type(default)
            parser.add_argument(
                flag, dest=prefix + f.name, type=kind, default=None, metavar=kind.__name__.upper(), help=help_text
            )
    for name, sub in nested:
        group = parser.add_argument_group(f"{prefix}{name}") if not prefix else parser
        _add_config_flags(group, sub, prefix=f"{prefix}{name}.")


def _overrides(args: argparse.Namespace) -> dict:
    """Nested TrainConfig overrides from the flags that were given on the command line."""
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    return {k: v for k, v in _dotted(args, "").items() if k in top}


def _dotted(args: argparse.Namespace, prefix: str) -> dict:
    """Nested overrides from the given flags whose dests start with ``prefix`` (the prefix removed)."""
    out: dict = {}
    for key, value in vars(args).items():
        if value is None or not key.startswith(prefix):
            continue
        node = out
        *parents, leaf = key[len(prefix) :].split(".")
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def _rollout_flags(parser: argparse.ArgumentParser, pairs: int) -> None:
    """Flags shared by the stand-alone analyses: rollouts, labelled pairs, teacher, seed, output folder."""
    parser.add_argument("--task", default="metaworld/sweep-into", help="task to roll out")
    parser.add_argument("--pairs", "--labels", dest="pairs", type=int, default=pairs, help="segment pairs to label")
    parser.add_argument("--episodes", type=int, default=20, help="rollout episodes (random mixed with the expert)")
    parser.add_argument("--seed", type=int, default=0, help="seed of rollouts, sampling and teacher")
    parser.add_argument("--out", type=Path, default=None, help="folder for outputs, cache and query logs")
    _add_config_flags(parser, TeacherConfig, prefix="teacher.")
    parser.add_argument("--teacher", dest="teacher.teacher", default=None, help="= --teacher.teacher")


def _build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="corerl", description="CoRe and its baselines: preference-aligned RL on MetaWorld.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    sub.add_parser("tasks", help="list the tasks")
    sub.add_parser("methods", help="list the methods")
    train = sub.add_parser("train", help="train a policy")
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
    short = train.add_argument_group("shortcuts")
    short.add_argument("--teacher", dest="teacher.teacher", default=None, help="= --teacher.teacher")
    short.add_argument("--proposer", dest="frm.proposer", default=None, help="= --frm.proposer")
    short.add_argument(
        "--frm-iterations",
        type=int,
        default=None,
        metavar="I",
        help="preference refinements of the formal reward (FRM^I): sets --frm.searches I+1",
    )
    short.add_argument(
        "--vlm-provider", dest="teacher.provider.provider", default=None, help="= --teacher.provider.provider"
    )
    short.add_argument("--vlm-model", dest="teacher.provider.model", default=None, help="= --teacher.provider.model")
    short.add_argument("--llm-provider", dest="frm.provider.provider", default=None, help="= --frm.provider.provider")
    short.add_argument("--llm-model", dest="frm.provider.model", default=None, help="= --frm.provider.model")
    evaluate = sub.add_parser("eval", help="evaluate a run's final policy and write a video")
    evaluate.add_argument("run_dir", type=Path)
    evaluate.add_argument("--episodes", type=int, default=10, help="evaluation episodes")
    stats = sub.add_parser("teacher-stats", help="label quality of a teacher against true progress (paper Fig. 5)")
    _rollout_flags(stats, pairs=1000)
    stats.add_argument("--segment", type=int, default=20, help="segment length")
    stats.add_argument("--batch", type=int, default=20, help="pairs per query session")
    frm = sub.add_parser("frm", help="the formal-reward search alone on labelled rollouts (F_p per candidate)")
    _rollout_flags(frm, pairs=500)
    frm.add_argument("--proposer", dest="frm.proposer", default=None, help="offline or llm")
    frm.add_argument("--iterations", type=int, default=5, help="searches")
    frm.add_argument("--candidates", type=int, default=4, help="candidates per search")
    _add_config_flags(frm, FormalConfig, prefix="frm.")
    rrm = sub.add_parser("rrm", help="learn a residual reward from labelled rollouts, session by session; rho")
    _rollout_flags(rrm, pairs=500)
    rrm.add_argument("--kl-weights", default="5,0", help="comma-separated alphas to compare on the same labels")
    rrm.add_argument("--frame-size", type=int, default=48, help="frame side the reward model consumes")
    _add_config_flags(rrm, ResidualConfig, prefix="rrm.")
    bench = sub.add_parser("bench", help="benchmarks, each beside its baseline, printed as a ratio")
    bench.add_argument(
        "what",
        choices=["sac", "overhead", "relabel", "render", "reward-model", "memory", "learning"],
        help="which benchmark",
    )
    bench.add_argument(
        "--steps",
        type=int,
        default=None,
        help="env steps (sac 3000, overhead 6000, learning 200k), transitions (relabel 500k) or run length (memory)",
    )
    bench.add_argument("--task", default=None, help="task (sac, render: sweep-into; overhead, learning: drawer-open)")
    bench.add_argument("--threads", type=int, default=2, help="torch threads (sac, overhead, reward-model)")
    bench.add_argument("--seed", type=int, default=0, help="seed of both learners (learning)")
    bench.add_argument("--eval-every", type=int, default=10_000, help="steps between evaluations (learning)")
    bench.add_argument("--out", default="runs/bench-learning", help="folder of the runs and the plot (learning)")
    report = sub.add_parser("report", help="paper-style table and learning curves of finished runs")
    report.add_argument("run_dirs", type=Path, nargs="+", help="run folders (or folders holding runs)")
    report.add_argument("--plot", type=Path, default=None, help="PNG path (default: report.png beside the first)")
    return parser


def _cmd_frm(args: argparse.Namespace) -> None:
    from corerl.analysis.standalone import run_frm

    teacher = apply_overrides(TeacherConfig(), _dotted(args, "teacher."))
    formal = apply_overrides(FormalConfig(), _dotted(args, "frm."))
    records = run_frm(
        args.task,
        formal.proposer,
        args.pairs,
        args.iterations,
        args.candidates,
        args.seed,
        teacher,
        formal,
        args.episodes,
        args.out,
    )
    tail = records.pop()
    print(f"{args.task}: {tail['labels']} labels, proposer {formal.proposer}, teacher {teacher.teacher}")
    for r in records:
        parts = [
            f"{cid[:8]} " + (f"F_p {fp:.3f}" if fp is not None else f"rejected ({reason[:60]})")
            for cid, status, fp, reason in r["candidates"]
        ]
        print(f"search {r['iteration']}: " + "; ".join(parts) + f"  -> best {r['best'][:8]} F_p {r['best_fp']:.3f}")
    print("chosen program:\n" + tail["best_source"])


def _cmd_rrm(args: argparse.Namespace) -> None:
    from corerl.analysis.standalone import run_rrm

    teacher = apply_overrides(TeacherConfig(), _dotted(args, "teacher."))
    residual = apply_overrides(ResidualConfig(), _dotted(args, "rrm."))
    try:
        alphas = [float(a) for a in args.kl_weights.split(",")]
    except ValueError:
        raise ConfigError(f"--kl-weights must be comma-separated numbers, got {args.kl_weights!r}") from None
    result = run_rrm(
        args.task, args.pairs, alphas, args.seed, teacher, residual, args.frame_size, args.episodes, out=args.out
    )
    print(
        f"{args.task}: {result['labels']} labels ({result['comparable']} comparable), teacher {teacher.teacher}, "
        f"{result['test_trajectories']} held-out successful expert trajectories"
    )
    for alpha, r in result["rho"].items():
        print(
            f"alpha {alpha:g}: Spearman rho with true progress along expert trajectories {r['spearman']:.3f} "
            f"(train accuracy {r.get('accuracy', float('nan')):.3f} after {r['sessions']} training sessions)"
        )
    print("paper (Fig. 6, real VLM): RRM 0.77, RRM w/o imp 0.56, RL-VLM-F 0.44")


def _cmd_bench(args: argparse.Namespace) -> None:
    import platform

    from corerl import bench

    task = {"task": args.task} if args.task else {}
    steps = {"steps": args.steps} if args.steps else {}
    result = {
        "sac": lambda: bench.bench_sac(threads=args.threads, **task, **steps),
        "overhead": lambda: bench.bench_overhead(threads=args.threads, **task, **steps),
        "relabel": lambda: bench.bench_relabel(args.steps or 500_000),
        "render": lambda: bench.bench_render(**({"task_name": args.task} if args.task else {})),
        "reward-model": lambda: bench.bench_reward_model(threads=args.threads),
        "memory": lambda: bench.bench_memory(args.steps or 500_000),
        "learning": lambda: bench.bench_learning(
            **task, **steps, seed=args.seed, eval_every=args.eval_every, out=args.out
        ),
    }[args.what]()
    import os

    result["machine"] = f"{os.cpu_count()} CPU cores, {platform.processor() or platform.machine()}"
    print(json.dumps(result, indent=2))


def _cmd_report(args: argparse.Namespace) -> None:
    from corerl.analysis.report import load_runs, plot, table

    runs = load_runs(args.run_dirs)
    print(table(runs))
    path = args.plot or Path(args.run_dirs[0]) / "report.png"
    print(f"learning curves: {plot(runs, path)}")


def _cmd_teacher_stats(args: argparse.Namespace) -> None:
    from corerl.analysis.labels import label_stats
    from corerl.analysis.standalone import label_rollout_pairs
    from corerl.tasks import task_spec

    spec = task_spec(args.task)
    config = apply_overrides(TeacherConfig(), _dotted(args, "teacher."))
    _, teacher, pairs, labels = label_rollout_pairs(
        args.task, config, args.pairs, args.episodes, args.segment, args.seed, out=args.out, batch=args.batch
    )
    stats = label_stats(pairs, labels)
    offline = " (offline stand-in)" if teacher.offline else ""
    print(f"{spec.name}  teacher {teacher.name}{offline}  pairs {stats['pairs']}  failed {stats['failed']}")
    print(
        f"correct {stats['correct_pct']:.1f} %  incorrect {stats['incorrect_pct']:.1f} %  "
        f"no preference {stats['no_preference_pct']:.1f} %  score Spearman rho {stats['score_spearman']:.3f}"
    )
    print("paper (Fig. 5, video level, real VLM): correct 51.5 %  incorrect 15.0 %  no preference 33.5 %  rho 0.48")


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
        overrides = _overrides(args)
        if args.frm_iterations is not None:
            if args.frm_iterations < 0:
                raise ConfigError(f"--frm-iterations must be >= 0, got {args.frm_iterations}")
            overrides.setdefault("frm", {})["searches"] = args.frm_iterations + 1
        config = apply_overrides(preset(args.preset), overrides)
        task_spec(config.task)
        get_method(config.method)
        out = args.out or Path("runs") / (
            f"{config.task.replace('/', '-')}_{config.method}_s{config.seed}_{datetime.now():%Y%m%d-%H%M%S}"
        )
        trainer = Trainer(config, out)
        print(f"run folder: {out}", file=sys.stderr)
    summary = trainer.run()
    print(json.dumps({k: v for k, v in summary.items() if k != "eval_curve"}, indent=2))
    from corerl.analysis.report import load_runs, plot

    curve = plot(load_runs([trainer.run_dir]), trainer.run_dir / "curves.png")
    print(f"\nrun folder: {trainer.run_dir}", file=sys.stderr)
    print(f"  learning curves: {curve}", file=sys.stderr)
    print(f"  summary:         {trainer.run_dir / 'summary.json'}", file=sys.stderr)
    if summary.get("video"):
        print(f"  video:           {trainer.run_dir / summary['video']}", file=sys.stderr)
    if summary.get("offline_stand_ins"):
        print(
            f"  NOTE: offline stand-ins were used for the {' and the '.join(summary['offline_stand_ins'])} "
            "(no API model); see README 'Offline stand-ins'.",
            file=sys.stderr,
        )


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
            "teacher-stats": lambda: _cmd_teacher_stats(args),
            "frm": lambda: _cmd_frm(args),
            "rrm": lambda: _cmd_rrm(args),
            "report": lambda: _cmd_report(args),
            "bench": lambda: _cmd_bench(args),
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
