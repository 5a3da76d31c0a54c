"""The ``corerl`` argument parser: every subcommand; ``train``'s flags come from :mod:`corerl.cli_train`."""

from __future__ import annotations

import argparse
from pathlib import Path

from corerl.cli_flags import Formatter, Parser, add_command, add_section, int_at_least, wrap_text
from corerl.cli_train import DEFAULT_PRESET, add_train, preset_flag
from corerl.config import PRESETS, FormalConfig, HumanConfig, ResidualConfig, TeacherConfig
from corerl.provenance import corerl_version

_ANALYSIS_USAGE = "%(prog)s [--task NAME] [--pairs N] [--seed N] [--out DIR] [--SECTION.SETTING VALUE ...]"


def _learners(text: str) -> tuple[str, ...]:
    from corerl.bench_sac import LEARNERS

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in LEARNERS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown learner(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(LEARNERS)}"
        )
    return names


def _rollout_flags(parser: argparse.ArgumentParser, pairs: int) -> None:
    """Flags shared by the stand-alone analyses: rollouts, labelled pairs, teacher, seed, output folder."""
    parser.add_argument("--task", default="metaworld/sweep-into", help="task to roll out")
    parser.add_argument(
        "--pairs", "--labels", dest="pairs", type=int_at_least(1), default=pairs, help="segment pairs to label"
    )
    parser.add_argument(
        "--episodes", type=int_at_least(1), default=20, help="rollout episodes (random mixed with the expert)"
    )
    parser.add_argument("--seed", type=int_at_least(0), default=0, help="seed of rollouts, sampling and teacher")
    parser.add_argument("--out", type=Path, default=None, help="folder for outputs, cache and query logs")
    parser.add_argument("--teacher", dest="teacher.teacher", metavar="NAME", help="= --teacher.teacher")
    add_section(parser, TeacherConfig(), "teacher.", TeacherConfig.__doc__ or "")


def _add_sweep(sub) -> None:
    sweep = add_command(
        sub,
        "sweep",
        "run a grid of tasks x methods x seeds (x settings) into one folder, resumably (Ray or local)",
        "Run a grid of tasks x methods x seeds (x settings): one ordinary run folder per trial, named by its "
        "coordinates, and a manifest (sweep.json). Rerunning the same command skips finished trials and continues "
        "started ones from their checkpoints.",
        usage="corerl sweep --tasks T[,T...] --methods M[,M...] --seeds S[,S...] --out DIR [--preset NAME]\n"
        "                    [--steps N] [--set FIELD=V[,V...] ...] [--engine ray|local] [--cpus-per-trial C] ...",
    )
    grid = sweep.add_argument_group("grid")
    grid.add_argument("--tasks", required=True, help="comma-separated task names (corerl tasks)")
    grid.add_argument("--methods", required=True, help="comma-separated method names (corerl methods)")
    grid.add_argument("--seeds", default="0,1,2", help="comma-separated seeds (default: 0,1,2)")
    preset_flag(
        grid, DEFAULT_PRESET, f"settings every trial starts from: {', '.join(PRESETS)} (default: {DEFAULT_PRESET})"
    )
    grid.add_argument("--steps", type=int_at_least(1), default=None, help="= --set steps=N")
    grid.add_argument(
        "--set",
        dest="settings",
        action="append",
        default=[],
        metavar="FIELD=V[,V]",
        help="a config field (dotted, as in config.json) and its values; several values make a grid axis "
        "(e.g. --set rrm.kl_weight=0,5); repeatable",
    )
    grid.add_argument("--out", type=Path, required=True, metavar="DIR", help="the sweep folder (rerun: the same)")
    grid.add_argument(
        "--archive",
        type=Path,
        default=None,
        metavar="DIR",
        help="copy each trial into DIR as it finishes, as `corerl archive --no-videos` does (no checkpoints, "
        "TensorBoard logs or label databases), with sweep.json; finished trials not yet there first",
    )
    grid.add_argument("--archive-videos", action="store_true", help="with --archive: also copy the videos")
    place = sweep.add_argument_group("placement")
    place.add_argument(
        "--engine",
        choices=["ray", "local"],
        default="ray",
        help="ray: a local Ray instance started here, or the cluster at --address; local: worker processes on "
        "this machine, no Ray needed (default: ray)",
    )
    place.add_argument("--address", default=None, help="join this Ray cluster (e.g. ray://head:10001 or auto)")
    place.add_argument(
        "--cpus-per-trial",
        type=float,
        default=1.0,
        metavar="C",
        help="CPUs each trial holds; its torch threads (default: 1)",
    )
    place.add_argument(
        "--gpus-per-trial", type=float, default=0.0, metavar="G", help="GPUs (fractions allowed) (default: 0)"
    )
    place.add_argument(
        "--max-concurrent",
        type=int_at_least(1),
        default=None,
        metavar="N",
        help="at most this many trials at once, e.g. for a provider's rate or budget (default: as many as fit)",
    )
    place.add_argument(
        "--torch-threads",
        type=int_at_least(1),
        default=None,
        metavar="T",
        help="torch threads per trial (default: its CPUs)",
    )
    place.add_argument("--retry-failed", action="store_true", help="run failed trials again (from their checkpoints)")
    place.add_argument(
        "--status-every", type=float, default=30.0, metavar="S", help="seconds between status lines (default: 30)"
    )


_EPILOG = """\
Start with `corerl tasks` and `corerl methods`, then for example
  corerl train --preset quick --task metaworld/button-press --method core
`corerl COMMAND --help` describes a command and its flags."""


def build_parser(
    preset_name: str = DEFAULT_PRESET,
    method: str | None = None,
    show_all: bool = False,
    values: dict[str, str] | None = None,
) -> argparse.ArgumentParser:
    """The ``corerl`` parser; ``train --help`` shows ``preset_name``'s defaults and the sections ``method`` reads
    given the ``values`` of :func:`requested_values` (every section with ``show_all``)."""
    parser = Parser(
        prog="corerl",
        description=wrap_text(
            "CoRe and its baselines: preference-aligned RL on MetaWorld and deformable tasks, with a reward program "
            "written by an LLM (the formal reward) plus a reward model learned from VLM preferences (the residual).",
            "",
        ),
        epilog=_EPILOG,
        formatter_class=Formatter,
    )
    parser.add_argument(
        "--version", action="version", version=f"corerl {corerl_version()}", help="print corerl's version and exit"
    )
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=Parser)
    tasks = add_command(
        sub,
        "tasks",
        "list the tasks",
        "The tasks: name, title and the paper's description of each, what the simulated VLM sees of it (its visible "
        "quantity) and where an episode starts.",
    )
    tasks.add_argument(
        "--all", action="store_true", help="also every other MetaWorld v3 task (each needs --task.description)"
    )
    add_command(
        sub,
        "methods",
        "list the methods",
        "The methods: name, the paper-table row each reproduces and what it does.",
    )
    add_train(sub, preset_name, method, show_all, values)
    evaluate = add_command(
        sub,
        "eval",
        "evaluate a run's policy into a folder of its own (never rewrites the run's files), with a video",
        "Evaluate a run's policy (deterministic actions): success rate, mean return and a video, written to a "
        "folder of its own; the run's files are never rewritten.",
    )
    evaluate.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run folder (its latest checkpoint)")
    evaluate.add_argument("--episodes", type=int_at_least(1), default=10, help="evaluation episodes (default: 10)")
    evaluate.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="result folder (default: RUN_DIR/eval/<time>)"
    )
    evaluate.add_argument(
        "--seed",
        type=int_at_least(0),
        default=None,
        help="environment seed (default: the run's evaluation seed, seed + 1000003)",
    )
    export = add_command(
        sub,
        "export",
        "write a run's policy as a standalone TorchScript or ONNX actor + JSON",
        "Write a run's policy as a standalone actor (policy.pt or policy.onnx, needing only torch or onnxruntime) "
        "and policy.json: observation layout, action limits, task, version.",
    )
    export.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run folder (its latest checkpoint)")
    export.add_argument(
        "--format", choices=["torchscript", "onnx"], default="torchscript", help="(default: torchscript)"
    )
    export.add_argument("--out", type=Path, default=None, metavar="DIR", help="folder (default: RUN_DIR/export)")
    quality = add_command(
        sub,
        "reward-quality",
        "each run's learned reward along held-out expert trajectories: rho with progress and a plot (Fig. 6)",
        "Each run's learned reward (formal, residual, their sum as trained; or the baseline's reward model), "
        "rebuilt from its checkpoint, along held-out successful expert trajectories: Spearman rho with true progress "
        "per method, mean +- std over seeds, and the normalised reward-vs-progress plot (paper Fig. 6). Each run's "
        "numbers are also written to reward_quality.json beside the plot; such a file (or a folder holding them) "
        "can be given in place of a run, so an archive without checkpoints can still be reported.",
    )
    quality.add_argument(
        "run_dirs",
        type=Path,
        nargs="+",
        metavar="RUN_DIR",
        help="run folders (at their last checkpoint), a sweep folder, folders holding runs, or reward_quality.json "
        "files of an earlier reward-quality (given, or under a folder holding no run with a checkpoint: an archive)",
    )
    quality.add_argument(
        "--episodes", type=int_at_least(1), default=10, help="held-out expert episodes per task (default: 10)"
    )
    quality.add_argument(
        "--out",
        type=Path,
        default=None,
        help="folder of reward_quality.png and .json (default: the first RUN_DIR, or the folder of a file given first)",
    )
    heat = add_command(
        sub,
        "heatmap",
        "each learned reward over a grid of the task object's positions, one PNG per method (Fig. 7)",
        "Each learned reward over a grid of the object's reset positions (the rest of the scene fixed), averaged "
        "over seeds: one PNG per method on a shared colour scale (paper Fig. 7).",
    )
    heat.add_argument(
        "run_dirs", type=Path, nargs="+", metavar="RUN_DIR", help="run folders, a sweep folder, or folders holding runs"
    )
    heat.add_argument("--task", default=None, help="only the runs of this task (default: every task among them)")
    heat.add_argument("--resolution", type=int_at_least(2), default=15, help="grid points per axis (default: 15)")
    heat.add_argument("--out", type=Path, default=None, help="folder of the PNGs (default: the first given)")
    stats = add_command(
        sub,
        "teacher-stats",
        "label quality of a teacher against true progress (paper Fig. 5)",
        "A labeler's correct / incorrect / no-preference shares on segment pairs of random and expert rollouts, "
        "and the Spearman rho of its per-frame scores with true progress (paper Fig. 5).",
        usage=_ANALYSIS_USAGE,
    )
    _rollout_flags(stats, pairs=1000)
    stats.add_argument(
        "--level",
        choices=("video", "image"),
        default="video",
        help="video: CoRe's labeler, shown each segment as a clip; image: RL-VLM-F's, shown one frame per segment "
        "(default: video)",
    )
    stats.add_argument(
        "--segment", type=int_at_least(1), default=None, help="segment length (default: 20 at video level, 1 at image)"
    )
    stats.add_argument("--batch", type=int_at_least(1), default=20, help="pairs per query session")
    add_section(stats, HumanConfig(), "human.", (HumanConfig.__doc__ or "") + " Default --out with it: runs/.")
    frm = add_command(
        sub,
        "frm",
        "the formal-reward search alone on labelled rollouts (F_p per candidate)",
        "The formal-reward search alone, on labelled rollouts: every candidate program's preference accuracy F_p "
        "per search, and the chosen program.",
        usage=_ANALYSIS_USAGE,
    )
    _rollout_flags(frm, pairs=500)
    frm.add_argument("--proposer", dest="frm.proposer", metavar="NAME", help="= --frm.proposer")
    frm.add_argument(
        "--task.description",
        dest="task_description",
        default="",
        metavar="TEXT",
        help="the task description the proposer reads instead of the task's own (one line; needed by a task "
        "outside the paper's, corerl tasks --all)",
    )
    frm.add_argument("--iterations", type=int_at_least(1), default=5, help="searches")
    frm.add_argument("--candidates", type=int_at_least(1), default=4, help="candidates per search")
    add_section(frm, FormalConfig(), "frm.", FormalConfig.__doc__ or "")
    rrm = add_command(
        sub,
        "rrm",
        "learn a residual reward from labelled rollouts, session by session; rho",
        "Learn residual rewards from labelled rollouts, session by session as a run does (one per alpha x "
        "importance temperature, the same labels per seed), and their Spearman rho with true progress along held-"
        "out expert trajectories (paper Fig. 6).",
        usage=_ANALYSIS_USAGE,
    )
    _rollout_flags(rrm, pairs=500)
    rrm.add_argument("--kl-weights", default="5,0", help="comma-separated alphas to compare on the same labels")
    rrm.add_argument(
        "--temperatures",
        default=None,
        metavar="TAUS",
        help="comma-separated importance temperatures tau to compare on the same labels, each with every alpha "
        "(default: --rrm.importance-temperature); given, or with --seeds, prints one table row per (alpha, tau)",
    )
    rrm.add_argument(
        "--seeds",
        default=None,
        metavar="SEEDS",
        help="comma-separated seeds, each with its own rollouts and labels (instead of --seed); prints a table of "
        "rho mean +- std over them per (alpha, tau)",
    )
    rrm.add_argument(
        "--model-seed",
        type=int_at_least(0),
        default=None,
        metavar="K",
        help="seed of the reward models' initialisation and minibatch order alone (default: --seed); the rollouts, "
        "labels and held-out trajectories stay those of --seed",
    )
    rrm.add_argument("--frame-size", type=int_at_least(8), default=48, help="frame side the reward model consumes")
    add_section(rrm, ResidualConfig(), "rrm.", ResidualConfig.__doc__ or "")
    bench = add_command(
        sub,
        "bench",
        "benchmarks, each beside its baseline, printed as a ratio",
        "Benchmarks, each beside its baseline, printed with the ratio: sac (the update vs Stable-Baselines3's), "
        "profile (where one SAC step's time goes, each part beside its matmul FLOPs at this CPU's matmul rate), "
        "overhead (the loop around it), relabel, render, reward-model, memory, layout (concurrent single-thread "
        "runs vs one run on every thread), lockstep (F_c's candidates' networks batched vs one after the other) "
        "and learning (env-dense SAC on drawer-open, corerl vs SB3; the bench extra).",
    )
    bench.add_argument(
        "what",
        choices=[
            "sac",
            "profile",
            "overhead",
            "relabel",
            "render",
            "reward-model",
            "memory",
            "frames",
            "learning",
            "layout",
            "lockstep",
        ],
        help="which benchmark",
    )
    bench.add_argument(
        "--steps",
        type=int_at_least(1),
        default=None,
        help="env steps (sac 2000, profile 1000, overhead 6000, frames 4000, layout 4000 per run, learning 200k), "
        "transitions (relabel 500k) or run length (memory)",
    )
    bench.add_argument(
        "--task",
        default=None,
        help="task (sac, profile, render: sweep-into; overhead, frames, layout, learning: drawer-open)",
    )
    bench.add_argument(
        "--threads",
        type=int_at_least(1),
        default=None,
        help="torch threads (overhead, reward-model: default 2; profile, lockstep: 1; sac: only this count "
        "instead of 1 and 2)",
    )
    bench.add_argument("--json", action="store_true", help="sac, profile: print the result as JSON")
    bench.add_argument(
        "--repeats", type=int_at_least(1), default=3, help="sac: runs per learner, taking turns (default 3)"
    )
    bench.add_argument(
        "--learners",
        type=_learners,
        default=None,
        help="sac: comma-separated subset of corerl,corerl-autograd,sb3,sbx (default: all)",
    )
    bench.add_argument(
        "--hidden-layers",
        type=int_at_least(1),
        default=None,
        help="sac, profile, learning: SAC's hidden layers of 256, every learner's (default: the metaworld preset's)",
    )
    bench.add_argument("--seed", type=int_at_least(0), default=0, help="seed of both learners (learning)")
    bench.add_argument(
        "--eval-every", type=int_at_least(1), default=10_000, help="steps between evaluations (learning)"
    )
    bench.add_argument("--out", default="runs/bench-learning", help="folder of the runs and the plot (learning)")
    _add_sweep(sub)
    report = add_command(
        sub,
        "report",
        "paper-style tables (mean ± std, IQM with 95% CI, steps to 80%, feedback and cost), one row per run, "
        "and learning curves",
        "Paper-style tables from run or sweep folders: success (or reward) mean ± std over seeds and IQM with a "
        "95 % stratified-bootstrap CI, P(CoRe > X) with its CI by the final evaluation and by the last 3, each "
        "cell beside the paper's value, steps to 80 %, labels, images, tokens, $, hours, and one row per run with "
        "its whole evaluation curve; runs whose settings differ are never pooled. Writes report.md, report.csv, "
        "the learning curves (report.png), the performance profile (report-profile.png) and P(CoRe > X) "
        "(report-improvement.png).",
    )
    report.add_argument(
        "run_dirs", type=Path, nargs="+", metavar="RUN_DIR", help="run folders, a sweep folder, or folders holding runs"
    )
    report.add_argument(
        "--out", type=Path, default=None, help="folder of report.md, report.csv and the PNGs (default: the first given)"
    )
    report.add_argument("--plot", type=Path, default=None, help="learning-curve PNG path (default: OUT/report.png)")
    report.add_argument(
        "--by",
        default="",
        help="settings that split rows even where they are pooled by default, e.g. sac.update,torch_threads",
    )
    keep = add_command(
        sub,
        "archive",
        "copy the results of finished runs or sweeps, without checkpoints, TensorBoard logs or label databases",
        "Copy the finished runs of run or sweep folders without what only resuming reads (checkpoints, TensorBoard "
        "logs, label databases unless --labels): report from the copy, share it, or rerun the sweep on it.",
    )
    keep.add_argument(
        "sources", type=Path, nargs="+", metavar="DIR", help="run folders, a sweep folder, or folders holding runs"
    )
    keep.add_argument("--out", type=Path, required=True, help="the archive folder (a run already there is replaced)")
    keep.add_argument(
        "--labels",
        action="store_true",
        help="also copy each run's preferences.sqlite and query_cache.sqlite (snapshots)",
    )
    keep.add_argument("--no-videos", action="store_true", help="leave out every .mp4 (e.g. to commit the archive)")
    agree = add_command(
        sub,
        "agreement",
        "Cohen's kappa and the confusion table of a folder's stored labels against another label source",
        "Cohen's kappa and the confusion table of a folder's stored labels against another source on the same "
        "pairs (a person against the simulated VLM, say).",
    )
    agree.add_argument("run_dir", type=Path, metavar="DIR", help="run or analysis folder holding preferences.sqlite")
    agree.add_argument(
        "--against",
        default="simulated",
        metavar="SOURCE",
        help="simulated or scripted (that offline teacher labels the stored pairs), visible (the simulated VLM "
        "without perception noise: what the shown frames show), truth (the order of the segments' mean true "
        "progress, for an analysis: Fig. 5's correct / incorrect split into the worse segment and a preference on a "
        "tie), or a folder holding preferences.sqlite (its labels matched by query id) (default: simulated)",
    )
    agree.add_argument(
        "--source", default=None, help="only the stored labels of this source (needed when the store holds several)"
    )
    agree.add_argument(
        "--task", default=None, help="task of the simulated teacher (default: the run's; needed without config.json)"
    )
    agree.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser
