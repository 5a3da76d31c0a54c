"""``corerl`` command line: tasks, methods, train, eval. Flags are generated from the config dataclasses.

Every config flag's help is its field's docstring, its accepted values come from the field's type (choices, range)
and its shown default is the value a run with the chosen ``--preset`` records in ``config.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from datetime import datetime
from pathlib import Path

import numpy as np

from corerl import cli_evidence as evidence
from corerl.cli_checks import check_endpoints, check_out, number_list
from corerl.cli_flags import dotted, flag_overrides, paths
from corerl.cli_parser import build_parser
from corerl.cli_train import DEFAULT_PRESET, requested_method, requested_preset, requested_values
from corerl.config import (
    FormalConfig,
    ResidualConfig,
    TeacherConfig,
    TrainConfig,
    apply_overrides,
    from_dict,
    preset,
)
from corerl.errors import CheckpointError, ConfigError, CorerlError, RunPaused
from corerl.provenance import command_line
from corerl.run_checks import check_run


def _cmd_frm(args: argparse.Namespace) -> None:
    from corerl.analysis.standalone import run_frm
    from corerl.tasks import check_description

    teacher = apply_overrides(TeacherConfig(), dotted(args, "teacher."), "teacher.")
    formal = apply_overrides(FormalConfig(), dotted(args, "frm."), "frm.")
    check_description(args.task, args.task_description)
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
        args.task_description,
    )
    tail = records.pop()
    print(f"{args.task}: {tail['labels']} labels, proposer {formal.proposer}, teacher {teacher.teacher}")
    for r in records:  # one line per candidate: its id, F_p (or why it was rejected) and components
        print(f"search {r['iteration']}: best {r['best'][:8]} F_p {r['best_fp']:.3f}")
        for cid, _, fp, reason, names in r["candidates"]:
            scored = f"F_p {fp:.3f}" if fp is not None else f"rejected ({reason[:60]})"
            print(f"  {cid[:8]} {scored}" + (f"  {', '.join(names)}" if names else ""))
    if args.out is not None:
        print(f"every program: {Path(args.out) / 'formal' / 'candidates'}")
    print("chosen program:\n" + tail["best_source"])


def _cmd_rrm(args: argparse.Namespace) -> None:
    from corerl.analysis.standalone import rrm_grid_table, run_rrm, run_rrm_grid

    teacher = apply_overrides(TeacherConfig(), dotted(args, "teacher."), "teacher.")
    residual = apply_overrides(ResidualConfig(), dotted(args, "rrm."), "rrm.")
    alphas = number_list(args.kl_weights, "--kl-weights")
    if args.temperatures is not None and getattr(args, "rrm.importance_temperature") is not None:
        raise ConfigError("give --temperatures or --rrm.importance-temperature, not both")
    taus = [residual.importance_temperature]
    if args.temperatures is not None:
        taus = number_list(args.temperatures, "--temperatures", open_low=True)
    if args.model_seed is not None and args.seeds is not None:
        raise ConfigError("give --model-seed with --seed, not with --seeds")
    study = {  # what both the single measurement and the table take
        "teacher_config": teacher,
        "residual_config": residual,
        "frame_size": args.frame_size,
        "episodes": args.episodes,
        "out": args.out,
        "model_seed": args.model_seed,
    }
    if args.temperatures is not None or args.seeds is not None:
        seeds = [args.seed] if args.seeds is None else number_list(args.seeds, "--seeds", int)
        grid = run_rrm_grid(args.task, args.pairs, alphas, taus, seeds, **study)

        def span(values: list[int]) -> str:
            return f"{min(values)}" if min(values) == max(values) else f"{min(values)}-{max(values)}"

        print(
            f"{args.task}: {span(grid['labels'])} labels per seed, teacher {teacher.teacher}, "
            f"seeds {','.join(map(str, seeds))}; Spearman rho with true progress along held-out successful expert "
            f"trajectories ({span(grid['test_trajectories'])} per seed), mean ± std over seeds"
        )
        print(_residual_settings(residual, args.frame_size))
        print(rrm_grid_table(grid["rows"]))
        return
    result = run_rrm(args.task, args.pairs, alphas, args.seed, **study)
    models = "" if args.model_seed is None else f", reward models seeded {args.model_seed}"
    print(
        f"{args.task}: {result['labels']} labels ({result['comparable']} comparable), teacher {teacher.teacher}, "
        f"{result['test_trajectories']} held-out successful expert trajectories{models}"
    )
    for (alpha, tau), r in result["rho"].items():
        print(
            f"alpha {alpha:g}{f', tau {tau:g}' if tau != 1.0 else ''}: Spearman rho with true progress along expert "
            f"trajectories {r['spearman']:.3f} "
            f"(train accuracy {r.get('accuracy', float('nan')):.3f} after {r['sessions']} training sessions)"
        )
    print(_residual_settings(residual, args.frame_size))
    print("paper (Fig. 6, real VLM): RRM 0.77, RRM w/o imp 0.56, RL-VLM-F 0.44")


def _residual_settings(residual: ResidualConfig, frame_size: int) -> str:
    """One line naming the reward learner's settings that differ from the defaults (the table gives tau)."""
    from dataclasses import asdict

    default = asdict(ResidualConfig())
    changed = [
        f"--rrm.{k.replace('_', '-')} {v:g}" if isinstance(v, float) else f"--rrm.{k.replace('_', '-')} {v}"
        for k, v in asdict(residual).items()
        if v != default[k] and k != "importance_temperature"
    ]
    return f"reward learner: {frame_size} px frames, " + (
        ", ".join(changed) if changed else "the default settings (the paper's)"
    )


_LIST_WIDTH = 100  # `corerl tasks` and `corerl methods` fit 100 columns


def _listing(rows: list[tuple[str, str, list[str]]]) -> None:
    """Print ``(name, label, texts)`` rows: name and label in columns, then each text wrapped beside them, the
    short ones packed onto one line with "; " (a text is never split while it fits a line)."""
    name_width, label_width = (max(len(row[k]) for row in rows) for k in (0, 1))
    indent = name_width + label_width + 2
    width = _LIST_WIDTH - indent
    for name, label, texts in rows:
        lines: list[str] = []
        for i, text in enumerate(texts):
            if i > 1 and len(lines[-1]) + 2 + len(text) <= width:
                lines[-1] += "; " + text
            else:
                lines += textwrap.wrap(text, width, break_on_hyphens=False)
        print(f"{name:{name_width}s} {label:{label_width}s} {lines[0]}")
        for line in lines[1:]:
            print(" " * indent + line)


def _cmd_tasks(everything: bool) -> None:
    from corerl.tasks import task_names, task_spec
    from corerl.tasks.metaworld import start_offset
    from corerl.tasks.visible import GENERIC_QUANTITY, visible_state

    rows = []
    for name in task_names(all=everything):
        spec = task_spec(name)
        own = bool(spec.description)
        texts = [
            spec.description or "(none of its own: --task.description)",
            f"visible: {visible_state(name).quantity if own else GENERIC_QUANTITY}",
        ]
        offset = start_offset(name) if name.startswith("metaworld/") else None
        if offset is not None:
            texts.append(f"start: gripper at object + ({offset[0]:g}, {offset[1]:g}, {offset[2]:g}) m")
        elif name.startswith("metaworld/"):
            texts.append("start: MetaWorld's own; the generic observation meanings")
        if name.startswith("metaworld/"):
            texts.append("--scene.disturbance: a moving red cube in every frame")
        rows.append((name, spec.title, texts))
    _listing(rows)


def _cmd_methods() -> None:
    from corerl.methods import get_method, method_names

    _listing([(name, get_method(name).paper_row, [get_method(name).description]) for name in method_names()])


def resolve_train_config(args: argparse.Namespace) -> tuple[TrainConfig, list[str]]:
    """The config ``corerl train`` runs with these (fresh-run) arguments, and the dotted paths of the given flags.

    The flags given change ``--config``'s settings (a run's ``config.json``) or else ``--preset``'s. Every value is
    checked here (:func:`corerl.config.validate`, :func:`corerl.run_checks.check_run`), before any work.
    """
    overrides = flag_overrides(args)
    if args.frm_iterations is not None:
        overrides.setdefault("frm", {})["searches"] = args.frm_iterations + 1
    if args.config is not None:
        if args.preset is not None:
            raise ConfigError("give --config or --preset, not both: the config file holds every setting")
        base = read_config(args.config)
    else:
        base = preset(args.preset or DEFAULT_PRESET)
    config = apply_overrides(base, overrides)
    given = paths(overrides)
    return check_run(config, given), given


def read_config(path: Path) -> TrainConfig:
    """The :class:`TrainConfig` in ``path`` (a run's ``config.json``, or a run folder holding one), checked as a
    resumed run's is: an unknown key, a wrong type or an invalid value is a one-line :class:`ConfigError`."""
    file = path / "config.json" if path.is_dir() else path
    if not file.is_file():
        raise ConfigError(
            f"--config {path}: no such file" + (" (a folder without config.json)" if path.is_dir() else "")
        )
    try:
        data = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"--config {file}: cannot be read ({err})") from None
    except json.JSONDecodeError as err:
        raise ConfigError(f"--config {file} is not JSON ({err.msg} at line {err.lineno})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"--config {file} must hold a JSON object of settings (a run's config.json)")
    try:
        return from_dict(data)
    except ConfigError as err:
        raise ConfigError(f"--config {file}: {err}") from None


def _check_choices(args: argparse.Namespace) -> None:
    """A fresh run names its task and method (on the command line or in --config's file): one line else."""
    from corerl.methods import method_names
    from corerl.tasks import task_names

    if args.config is not None:
        return
    missing = [name for name in ("task", "method") if getattr(args, name) is None]
    if missing:
        choices = {"task": ("tasks", task_names()), "method": ("methods", method_names())}
        listed = "; ".join(f"{choices[m][0]}: {', '.join(choices[m][1])}" for m in missing)
        raise ConfigError(
            f"corerl train needs {' and '.join('--' + m for m in missing)} (or --config RUN/config.json); {listed}"
        )


def _given_flags(argv: list[str]) -> list[str]:
    """The options in ``argv`` besides ``--resume`` (as typed, without values)."""
    flags = [arg.partition("=")[0] for arg in argv if arg.startswith("--") and arg != "--"]
    return list(dict.fromkeys(f for f in flags if f != "--resume"))


def _cmd_train(args: argparse.Namespace, argv: list[str]) -> None:
    if args.resume is not None:
        extra = _given_flags(argv)
        if extra:
            raise ConfigError(
                f"--resume continues {args.resume} exactly as its config.json says and takes no other flags "
                f"(got {' '.join(extra)}); for other settings start a new run with --out"
            )
        from corerl.trainer import CHECKPOINT, Trainer, load_run_config

        config = check_run(load_run_config(args.resume))
        if not (args.resume / CHECKPOINT).exists():
            raise CheckpointError(f"no checkpoint to resume at {args.resume / CHECKPOINT}")
        check_endpoints(config)
        trainer = Trainer(config, args.resume, resume=True, command=command_line(argv))
        print(f"resuming {args.resume} at step {trainer.step}", file=sys.stderr)
    else:
        config, _ = resolve_train_config(args)
        _check_choices(args)
        out = args.out or Path("runs") / (
            f"{config.task.replace('/', '-')}_{config.method}_s{config.seed}_{datetime.now():%Y%m%d-%H%M%S}"
        )
        check_out(out)
        check_endpoints(config)
        from corerl.trainer import CHECKPOINT, Trainer

        if (out / CHECKPOINT).exists():
            raise CheckpointError(f"--out {out} already holds a run; continue it with --resume {out} or another --out")
        trainer = Trainer(config, out, command=command_line(argv))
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
            "(no API model); see docs/offline-stand-ins.md.",
            file=sys.stderr,
        )


def _cmd_eval(args: argparse.Namespace) -> None:
    from corerl.policy import load_policy
    from corerl.rollouts import run_episodes
    from corerl.tasks import make_task
    from corerl.trainer import EVAL_SEED_OFFSET
    from corerl.video import write_mp4

    policy = load_policy(args.run_dir)
    config = policy.config
    out = args.out or args.run_dir / "eval" / datetime.now().strftime("%Y%m%d-%H%M%S")
    check_out(out)
    if (out / "eval.json").exists():
        raise ConfigError(f"--out {out} already holds an evaluation; give another --out")
    seed = config["seed"] + EVAL_SEED_OFFSET if args.seed is None else args.seed
    task = make_task(policy.task, seed, config.get("scene", {}).get("start", "near"))
    measured = run_episodes(
        lambda obs: policy.predict(obs, deterministic=True)[0], task, args.episodes, config["video_size"]
    )
    video = write_mp4(out / "video.mp4", measured.frames)
    result = {
        "run": str(args.run_dir),
        "step": policy.step,
        "episodes": args.episodes,
        "environment_seed": seed,
        "success_rate": float(np.mean(measured.successes)),
        "mean_return": float(np.mean(measured.returns)),
        "video": str(video),
    }
    (out / "eval.json").write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


def _cmd_export(args: argparse.Namespace) -> None:
    from corerl.policy import export_policy

    out = args.out or args.run_dir / "export"
    check_out(out)
    model, meta = export_policy(args.run_dir, out, args.format)
    print(f"{args.format} policy: {model}\nits layout:   {meta}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``corerl`` console script."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(requested_preset(argv), requested_method(argv), "--help-all" in argv, requested_values(argv))
    args = parser.parse_args(argv)
    if args.command is None:  # bare `corerl`: what it can do
        parser.print_help()
        return 0
    try:
        if args.command == "sweep":
            return evidence.cmd_sweep(args, argv)
        {
            "tasks": lambda: _cmd_tasks(args.all),
            "methods": lambda: _cmd_methods(),
            "train": lambda: _cmd_train(args, argv),
            "eval": lambda: _cmd_eval(args),
            "export": lambda: _cmd_export(args),
            "heatmap": lambda: evidence.cmd_heatmap(args),
            "reward-quality": lambda: evidence.cmd_reward_quality(args),
            "teacher-stats": lambda: evidence.cmd_teacher_stats(args),
            "frm": lambda: _cmd_frm(args),
            "rrm": lambda: _cmd_rrm(args),
            "report": lambda: evidence.cmd_report(args),
            "archive": lambda: evidence.cmd_archive(args),
            "agreement": lambda: evidence.cmd_agreement(args),
            "bench": lambda: evidence.cmd_bench(args),
        }[args.command]()
    except RunPaused as err:
        sys.stderr.write(f"corerl: paused: {err}\n")
        return 3
    except CorerlError as err:
        sys.stderr.write(f"corerl: error: {err}\n")
        return 2
    except KeyboardInterrupt:
        again = "rerun the same command" if args.command == "sweep" else "resume with --resume RUN_DIR"
        sys.stderr.write(f"corerl: interrupted; {again} (continues from the last checkpoint)\n")
        return 130
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
