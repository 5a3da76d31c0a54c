"""``corerl`` commands that measure and compare runs: bench, report, archive, sweep, agreement, teacher-stats,
reward-quality, heatmap."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from corerl.cli_checks import check_endpoints, check_out, name_list, number_list
from corerl.cli_flags import dotted
from corerl.config import HumanConfig, TeacherConfig, TrainConfig, apply_overrides
from corerl.errors import ConfigError
from corerl.provenance import command_line


def cmd_bench(args: argparse.Namespace) -> None:
    from corerl import bench
    from corerl.machine import machine_info

    task = {"task": args.task} if args.task else {}
    steps = {"steps": args.steps} if args.steps else {}
    if args.what == "sac":
        from corerl.bench_sac import bench_sac, format_sac, json_rows

        threads = (args.threads,) if args.threads else (1, 2)
        learners = {"learners": args.learners} if args.learners else {}
        result = bench_sac(
            **task, **steps, threads=threads, repeats=args.repeats, hidden_layers=args.hidden_layers, **learners
        )
        result["machine"] = machine_info()
        print(json_rows(result) if args.json else format_sac(result))
        return
    if args.what == "profile":
        from corerl.bench_profile import bench_profile, format_profile

        result = bench_profile(**task, **steps, threads=args.threads or 1, hidden_layers=args.hidden_layers)
        print(json.dumps(result, indent=2) if args.json else format_profile(result))
        return
    result = {
        "overhead": lambda: bench.bench_overhead(threads=args.threads or 2, **task, **steps),
        "relabel": lambda: bench.bench_relabel(args.steps or 500_000),
        "render": lambda: bench.bench_render(**({"task_name": args.task} if args.task else {})),
        "reward-model": lambda: bench.bench_reward_model(threads=args.threads or 2),
        "memory": lambda: bench.bench_memory(args.steps or 500_000),
        "frames": lambda: bench.bench_frames(**task, **steps, threads=args.threads or 2),
        "layout": lambda: bench.bench_layout(**task, **steps),
        "lockstep": lambda: bench.bench_lockstep(threads=args.threads or 1),
        "learning": lambda: bench.bench_learning(
            **task, **steps, seed=args.seed, eval_every=args.eval_every, out=args.out, hidden_layers=args.hidden_layers
        ),
    }[args.what]()
    result["machine"] = machine_info()
    print(json.dumps(result, indent=2))


def cmd_agreement(args: argparse.Namespace) -> None:
    from corerl.analysis.agreement import agreement, format_agreement

    result = agreement(args.run_dir, args.against, source=args.source, task=args.task)
    print(json.dumps(result, indent=2) if args.json else format_agreement(result))


def cmd_report(args: argparse.Namespace) -> None:
    from corerl.analysis.comparisons import improvement_plot, profile_plot
    from corerl.analysis.report import check_by, group_runs, load_runs, plot, table, unfinished, write_csv

    runs = load_runs(args.run_dirs)
    by = check_by(runs, args.by or "")
    text = table(runs, by)
    missing = unfinished(args.run_dirs)
    if missing:
        text += f"\n\nNot in the tables ({len(missing)} trials not done): {', '.join(missing)}"
    out = args.out or Path(args.run_dirs[0])
    out.mkdir(parents=True, exist_ok=True)
    sources = " ".join(str(d) for d in args.run_dirs)
    (out / "report.md").write_text(f"# corerl report {sources}\n\n{text}\n")
    print(text)
    print(f"\nmarkdown: {out / 'report.md'}")
    print(f"csv:      {write_csv(runs, out / 'report.csv', by)}")
    print(f"curves:   {plot(runs, args.plot or out / 'report.png', by)}")
    groups = group_runs(runs, by)[0]
    profile = profile_plot(groups, out / "report-profile.png")
    if profile is not None:
        print(f"profile:  {profile}")
    improvement = improvement_plot(groups, out / "report-improvement.png")
    if improvement is not None:
        print(f"P(CoRe > X): {improvement}")


def cmd_archive(args: argparse.Namespace) -> None:
    from corerl.archive import archive

    check_out(args.out)
    done = archive(args.sources, args.out, labels=args.labels, videos=not args.no_videos)
    failed = f" and {len(done.failed)} failed" if done.failed else ""
    print(f"archived {len(done.runs)} finished runs{failed} ({done.bytes / 1e6:.1f} MB) into {args.out}")
    if done.unfinished:
        print(f"left out {len(done.unfinished)} unfinished: {', '.join(done.unfinished)}")


def cmd_sweep(args: argparse.Namespace, argv: list[str]) -> int:
    from corerl.sweep import Grid, Resources, parse_set, plan_sweep, run_sweep

    if args.archive_videos and args.archive is None:
        raise ConfigError("--archive-videos needs --archive DIR")
    overrides = parse_set(args.settings)
    if args.steps is not None:
        if "steps" in overrides:
            raise ConfigError("give --steps or --set steps=..., not both")
        overrides["steps"] = (args.steps,)
    grid = Grid(
        tasks=tuple(name_list(args.tasks, "--tasks")),
        methods=tuple(name_list(args.methods, "--methods")),
        seeds=tuple(number_list(args.seeds, "--seeds", int)),
        preset=args.preset,
        overrides=overrides,
    )
    resources = Resources(args.engine, args.address, args.cpus_per_trial, args.gpus_per_trial, args.max_concurrent)
    checked = set()
    for trial in plan_sweep(grid, args.out, resources, args.torch_threads):
        key = json.dumps([dataclasses.asdict(trial.config.teacher), dataclasses.asdict(trial.config.frm)])
        if key not in checked:  # each real endpoint once, before any trial starts
            checked.add(key)
            check_endpoints(trial.config)
    counts = run_sweep(
        grid,
        args.out,
        resources,
        command=command_line(argv),
        torch_threads=args.torch_threads,
        retry_failed=args.retry_failed,
        status_every=args.status_every,
        archive_to=args.archive,
        archive_videos=args.archive_videos,
    )
    print(json.dumps(counts))
    return 0 if counts["done"] == counts["trials"] else 1  # failed, or run by another process


def cmd_teacher_stats(args: argparse.Namespace) -> None:
    from corerl.analysis.labels import label_stats
    from corerl.analysis.standalone import label_rollout_pairs
    from corerl.feedback.teachers import PAPER_RATES
    from corerl.tasks import task_spec

    spec = task_spec(args.task)
    config = apply_overrides(TeacherConfig(), dotted(args, "teacher."), "teacher.")
    human = apply_overrides(HumanConfig(), dotted(args, "human."), "human.")
    out = args.out
    if out is None and config.teacher == "human":
        out = Path("runs") / f"teacher-stats_{args.task.replace('/', '-')}_human_s{args.seed}"
    defaults = TrainConfig()  # CoRe's segments (rrm) at video level, RL-VLM-F's (rlvlmf) at image level
    segment = args.segment or (defaults.rrm if args.level == "video" else defaults.rlvlmf).segment
    _, teacher, pairs, labels = label_rollout_pairs(
        args.task, config, args.pairs, args.episodes, segment, args.seed, out=out, batch=args.batch, human=human,
        level=args.level,
    )  # fmt: skip
    stats = label_stats(pairs, labels)
    offline = " (offline stand-in)" if teacher.offline else ""
    print(
        f"{spec.name}  teacher {teacher.name}{offline}  {args.level} level, {segment}-step segments  "
        f"pairs {stats['pairs']}  failed {stats['failed']}"
    )
    print(
        f"correct {stats['correct_pct']:.1f} %  incorrect {stats['incorrect_pct']:.1f} %  "
        f"no preference {stats['no_preference_pct']:.1f} %  score Spearman rho {stats['score_spearman']:.3f}"
    )
    paper = PAPER_RATES[args.level]
    rho = "  rho 0.48" if args.level == "video" else ""
    print(
        f"paper (Fig. 5, {args.level} level, real VLM): correct {paper[0]} %  incorrect {paper[1]} %  "
        f"no preference {paper[2]} %{rho}"
    )


def cmd_reward_quality(args: argparse.Namespace) -> None:
    from corerl.analysis import reward_quality as rq

    first = Path(args.run_dirs[0])
    out = args.out or (first.parent if first.is_file() else first)
    runs, files = rq.measure_sources(args.run_dirs)
    saved = [r for f in files for r in rq.load_measures(f)]
    records = rq.merge_measures(rq.measure(runs, episodes=args.episodes), saved)
    rows = rq.aggregate(records)
    read = len({(r["source"], r["run"]) for r in records if "source" in r})
    print(
        f"Spearman rho of each learned reward with true progress along {rows[0]['trajectories']} held-out successful "
        "expert trajectories per task (paper Fig. 6), mean ± std over the runs' seeds, then each seed's (-: the "
        f"reward was constant along every trajectory, no rank order); {len(runs)} run(s) rebuilt from their "
        f"checkpoints, {read} read from {rq.MEASURES} files"
    )
    print("\n| task | method | component | rho | n | per seed |\n|---|---|---|---|---|---|")
    for r in rows:
        rho, each = rq.rho_texts(r)
        print(f"| {r['task'].split('/')[-1]} | {r['method']} | {r['component']} | {rho} | {r['n']} | {each} |")
    print("\npaper (Fig. 6, real VLM, sweep-into): RRM 0.77, RRM w/o imp 0.56, RL-VLM-F 0.44")
    print(f"records: {rq.save_measures(records, out)}")
    print(f"plot: {rq.plot_reward_quality(rows, out / 'reward_quality.png')}")


def cmd_heatmap(args: argparse.Namespace) -> None:
    from corerl.analysis.heatmap import heatmaps, plot_heatmaps
    from corerl.analysis.learned import run_folders

    maps = heatmaps(run_folders(args.run_dirs), args.task, args.resolution)
    out = args.out or Path(args.run_dirs[0])
    for m, path in zip(maps, plot_heatmaps(maps, out), strict=True):
        finite = m["mean"][np.isfinite(m["mean"])]
        print(
            f"{m['task']} {m['method']} (n={m['n']}, seeds {','.join(map(str, m['seeds']))}): reward "
            f"{finite.min():.4g} to {finite.max():.4g} over {finite.size} placements -> {path}"
        )
