"""The ``corerl`` argument parser: flags generated from the config dataclasses, help with each preset's defaults."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

from corerl.config import (
    METHOD_SECTIONS,
    PRESET_DOCS,
    PRESETS,
    RUN_SECTIONS,
    SECTION_NEEDS,
    FormalConfig,
    HumanConfig,
    LogConfig,
    ResidualConfig,
    SACConfig,
    TeacherConfig,
    TrainConfig,
    field_docs,
    field_specs,
    flag,
    method_sections,
    preset,
)
from corerl.provenance import corerl_version

DEFAULT_PRESET = "metaworld"
ADVANCED: dict[type, frozenset[str]] = {
    TrainConfig: frozenset({"reward_batch", "buffer_capacity", "video_size", "progress_bar"}),
    SACConfig: frozenset({"alpha_lr", "init_temperature", "tau", "target_update_every", "log_std_min", "log_std_max"}),
    TeacherConfig: frozenset(
        {"noise_scale", "threshold_scale", "not_started", "depth_weight", "confusions", "score_noise", "score_step"}
        | {"beta", "gamma", "eps_mistake", "eps_skip", "eps_equal"}
    ),
    FormalConfig: frozenset({"init_eval_episodes", "feedback_episodes", "cpu_s", "memory_mb"}),
    LogConfig: frozenset({"wandb_entity", "wandb_mode"}),
    ResidualConfig: frozenset(
        {"importance_temperature", "max_epochs", "early_stop_accuracy", "augment_shift", "weight_decay"}
        | {"label_smoothing"}
    ),
}
"""Settings ``train --help`` leaves to ``--help-all`` (the simulated and scripted teachers' calibration, SAC's and
the reward models' finer knobs, the sandbox limits): accepted all the same."""
_SHORTCUTS = {
    "--teacher": "teacher.teacher",
    "--proposer": "frm.proposer",
    "--vlm-provider": "teacher.provider.provider",
    "--vlm-model": "teacher.provider.model",
    "--llm-provider": "frm.provider.provider",
    "--llm-model": "frm.provider.model",
}
"""``corerl train``'s short flags and the setting each sets."""
_ANALYSIS_USAGE = "%(prog)s [--task NAME] [--pairs N] [--seed N] [--out DIR] [--SECTION.SETTING VALUE ...]"


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        sys.stderr.write(f"corerl: error: {message}\n")
        raise SystemExit(2)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written (pre-wrapped); a flag too long for the help column starts its help on its own
    line (two spaces after it), the rest in the column."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=34, width=_width())

    def _split_lines(self, text: str, width: int) -> list[str]:
        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)

    def _format_action(self, action: argparse.Action) -> str:
        invocation = self._format_action_invocation(action)
        lead = f"{' ' * self._current_indent}{invocation}  "
        if action.help and len(lead) > self._max_help_position and action.nargs != argparse.PARSER:
            column = min(self._action_max_length + 2, self._max_help_position)
            words = " ".join(self._expand_help(action).split())
            first = textwrap.wrap(words, max(self._width - len(lead), 1), break_on_hyphens=False)[:1]
            if first and len(first[0]) >= 20:  # room enough beside the flag
                rest = self._split_lines(words[len(first[0]) :], self._width - column)
                return "".join([lead + first[0] + "\n", *(" " * column + line + "\n" for line in rest)])
        return super()._format_action(action)


def _width() -> int:
    return max(60, min(shutil.get_terminal_size().columns, 120) - 2)


def _heading(name: str, note: str) -> str:
    """A help group's title: its flags' prefix and what the section is, wrapped (argparse adds the colon)."""
    return textwrap.fill(f"{name}  {note.rstrip('.')}", _width(), subsequent_indent="    ", break_on_hyphens=False)


def _wrap(text: str, indent: str = "  ") -> str:
    return textwrap.fill(text, _width(), initial_indent=indent, subsequent_indent=indent, break_on_hyphens=False)


def _command(sub, name: str, summary: str, description: str | None = None, **kwargs) -> argparse.ArgumentParser:
    """Subcommand ``name``: ``summary`` in ``corerl --help``'s list, ``description`` (default: the summary) atop its
    own ``--help``."""
    text = description or summary[0].upper() + summary[1:] + "."
    kwargs.setdefault("formatter_class", _Formatter)
    return sub.add_parser(name, help=summary.replace("%", "%%"), description=_wrap(text, ""), **kwargs)


def _learners(text: str) -> tuple[str, ...]:
    from corerl.bench_sac import LEARNERS

    names = tuple(n.strip() for n in text.split(",") if n.strip())
    unknown = [n for n in names if n not in LEARNERS]
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f"unknown learner(s) {', '.join(unknown) or '(none)'}; choose from {', '.join(LEARNERS)}"
        )
    return names


def _int_at_least(low: int):
    """argparse type: an integer >= ``low`` (the error names the flag, as argparse adds it)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = "int"
    return parse


def _shown(value) -> str:
    """A default as the help shows it: JSON, so ``json.loads`` of it is the value in ``config.json``."""
    return json.dumps(value)


def _add_section(
    parser: argparse.ArgumentParser,
    section,
    prefix: str,
    note: str,
    same_as: dict[type, str] | None = None,
    shown: Callable[[str], bool] = lambda path: True,
    brief: bool = False,
) -> None:
    """A help group ``--<prefix>*`` with one flag per field of dataclass instance ``section``, then one group per
    nested section. Dests are the dotted field paths (default None = not given); the help shows ``section``'s own
    values as the defaults. A section of a class met before (``rlvlmf`` after ``rrm``) refers to the first one's
    help and shows only its own defaults. A section whose ``shown(path)`` is False (``path``: ``"teacher.provider"``)
    is left out of the help; its flags are accepted all the same. ``brief``: each flag's help is the first sentence
    of its field's docstring.
    """
    same_as = {} if same_as is None else same_as
    cls = type(section)
    listed = shown(prefix[:-1])
    advanced = ADVANCED.get(cls, frozenset()) if brief else frozenset()
    group, docs = parser, {}
    if listed:
        earlier = same_as.setdefault(cls, prefix)
        if earlier != prefix:
            note += f" The settings of {flag(earlier)}* (see there), with this section's defaults."
        hidden = sum(name in advanced for name in field_specs(cls))
        note = note.rstrip(".") + (f" ({hidden} more: --help-all)" if hidden else "")
        group = parser.add_argument_group(_heading(f"{flag(prefix)}*", note))
        docs = field_docs(cls) if earlier == prefix else {}
    nested = []
    for name, spec in field_specs(cls).items():
        default = getattr(section, name)
        if dataclasses.is_dataclass(default):
            nested.append(name)
        else:
            doc = docs.get(name, "")
            text = first_sentence(doc) if brief else doc
            _add_flag(group, prefix + name, spec, default, text, shown=listed and name not in advanced)
    for name in nested:
        _add_section(parser, getattr(section, name), f"{prefix}{name}.", field_docs(cls)[name], same_as, shown, brief)


_SENTENCE_END = re.compile(r"(?<=[.!?])(?<!e\.g\.)(?<!i\.e\.)(?<!\bvs\.)\s+")


def first_sentence(doc: str) -> str:
    """The first sentence of a field's docstring (what ``train --help`` shows; ``--help-all``: the whole text)."""
    return _SENTENCE_END.split(" ".join(doc.split()), maxsplit=1)[0]


def _add_flag(group, path: str, spec, default, doc: str, metavar: str | None = None, shown: bool = True) -> None:
    """The flag of field ``path``: help = ``doc``, the default shown and the accepted values (unless choices)."""
    accepted = spec.describe() if spec.choices is None else ""
    shown_default = f"(default: {_shown(default)}{'; ' + accepted if accepted else ''})"
    help_text = f"{doc} {shown_default}".strip().replace("%", "%%") if shown else argparse.SUPPRESS
    if spec.kind is bool:
        group.add_argument(flag(path), dest=path, action=argparse.BooleanOptionalAction, default=None, help=help_text)
        return
    if metavar is None:
        metavar = "{" + ",".join(map(str, spec.choices)) + "}" if spec.choices else spec.kind.__name__.upper()
    group.add_argument(flag(path), dest=path, type=spec.kind, default=None, metavar=metavar, help=help_text)


def dotted(args: argparse.Namespace, prefix: str) -> dict:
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


def flag_overrides(args: argparse.Namespace) -> dict:
    """Nested TrainConfig overrides from the flags that were given on the command line."""
    top = {f.name for f in dataclasses.fields(TrainConfig)}
    return {k: v for k, v in dotted(args, "").items() if k in top}


def paths(tree: dict, prefix: str = "") -> list[str]:
    """Dotted paths of the leaves of a nested override dict."""
    out = []
    for key, value in tree.items():
        out += paths(value, f"{prefix}{key}.") if isinstance(value, dict) else [prefix + key]
    return out


def _rollout_flags(parser: argparse.ArgumentParser, pairs: int) -> None:
    """Flags shared by the stand-alone analyses: rollouts, labelled pairs, teacher, seed, output folder."""
    parser.add_argument("--task", default="metaworld/sweep-into", help="task to roll out")
    parser.add_argument(
        "--pairs", "--labels", dest="pairs", type=_int_at_least(1), default=pairs, help="segment pairs to label"
    )
    parser.add_argument(
        "--episodes", type=_int_at_least(1), default=20, help="rollout episodes (random mixed with the expert)"
    )
    parser.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of rollouts, sampling and teacher")
    parser.add_argument("--out", type=Path, default=None, help="folder for outputs, cache and query logs")
    parser.add_argument("--teacher", dest="teacher.teacher", metavar="NAME", help="= --teacher.teacher")
    _add_section(parser, TeacherConfig(), "teacher.", TeacherConfig.__doc__ or "")


def _train_epilog(name: str, method: str | None, show_all: bool, unlisted: dict[str, str]) -> str:
    lines = ["presets (--preset NAME):"]
    lines += [
        textwrap.fill(
            PRESET_DOCS.get(p, "") if show_all else re.split(r"[:;]", PRESET_DOCS.get(p, ""))[0],
            _width(),
            initial_indent=f"  {p:11s} ",
            subsequent_indent=" " * 14,
            break_on_hyphens=False,
        )
        for p in PRESETS
    ]
    if show_all:
        listed = "Listed: every section"
    elif method is not None:
        own = [f"{flag(s)}.*" for s in method_sections(method) if s not in RUN_SECTIONS and s not in unlisted]
        listed = f"Listed: what every run reads and --method {method}'s {', '.join(own)}"
        if not own:
            listed = f"Listed: what every run reads (--method {method} reads nothing more)"
        listed += f" ({', '.join(unlisted.values())})" if unlisted else ""
    else:
        listed = "Listed: what every run reads; `corerl train --method NAME --help` adds the method's sections"
    note = (
        f"{listed}; --help-all: every section, each setting in full. Defaults shown: --preset {name}'s, as its run "
        "records them in config.json (`corerl train --preset NAME --help`: another preset's)."
    )
    return "\n".join([*lines, "", _wrap(note, "")])


def _preset_flag(group, default: str | None, help_text: str) -> None:
    group.add_argument("--preset", default=default, choices=list(PRESETS), metavar="NAME", help=help_text)


def _add_train(
    sub, preset_name: str, method: str | None = None, show_all: bool = False, values: dict[str, str] | None = None
) -> None:
    """``corerl train``: every config field is a flag. The help lists the sections ``method`` reads (none given:
    those every run reads), those of :data:`SECTION_NEEDS` only where ``values`` (dotted setting -> the value given)
    has the value they need; every section with ``show_all``."""
    from corerl.methods import method_names
    from corerl.tasks import task_names

    defaults = preset(preset_name)
    visible = None if show_all else set(method_sections(method) if method in METHOD_SECTIONS else RUN_SECTIONS)
    values = values or {}
    unlisted = {  # sections the method reads only with a setting's value not given: section -> that option
        path: f"{flag(path)}.* only with {_option_of(setting)} {value}"
        for path, (setting, value) in SECTION_NEEDS.items()
        if visible is not None and path.split(".")[0] in visible and values.get(setting) != value
    }

    def shown(path: str) -> bool:
        if visible is None:
            return True
        parts = path.split(".")
        return parts[0] in visible and not any(".".join(parts[: i + 1]) in unlisted for i in range(len(parts)))

    train = _command(
        sub,
        "train",
        "train a policy with a method on a task (every setting is a flag)",
        "Train a policy with a method on a task into a run folder; every setting of the run is a flag.",
        usage="corerl train --task NAME --method NAME [--preset NAME | --config FILE]\n"
        "                    [--steps N] [--seed N] [--out DIR] [--SECTION.SETTING V ...]\n"
        "       corerl train --resume RUN_DIR",
        epilog=_train_epilog(preset_name, method, show_all, unlisted),
        add_help=False,
    )
    hidden = "" if show_all else f" ({len(ADVANCED[TrainConfig])} more: --help-all)"
    run = train.add_argument_group("run" + hidden)
    run.add_argument("-h", "--help", action="help", help="show this page (with --method NAME: that method's)")
    run.add_argument(
        "--help-all", action="help", help="show every section's settings in full, not only --method's first sentences"
    )
    _preset_flag(run, None, f"named settings to start from (listed below; default: {DEFAULT_PRESET})")
    run.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="RUN/config.json",
        help="start from this file's settings (a run's config.json, or its folder) instead of a preset's; the flags "
        "given change them (e.g. --seed 3 --out DIR)",
    )
    run.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="run folder (default: runs/<task>_<method>_s<seed>_<time>)",
    )
    run.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="RUN_DIR",
        help="continue RUN_DIR from its last checkpoint, as its config.json says (no other flags)",
    )
    docs = dict(field_docs(TrainConfig))
    choices = {"task": task_names(), "method": method_names()}
    sections = []
    for name, spec in field_specs(TrainConfig).items():
        if dataclasses.is_dataclass(spec.kind):
            sections.append(name)
        elif name in choices:  # required: no default to show
            listing = ", ".join(choices[name]) if show_all or name == "method" else "see `corerl tasks`"
            text = f"{docs[name].rstrip('.')}, required (unless --config): {listing}"
            run.add_argument(flag(name), dest=name, default=None, metavar="NAME", help=text)
        else:
            hide = not show_all and name in ADVANCED[TrainConfig]
            text = docs[name] if show_all else first_sentence(docs[name])
            _add_flag(run, name, spec, getattr(defaults, name), text, shown=not hide)

    def help_of(dest: str, text: str) -> str:  # a shortcut is listed where the section it sets is
        return text if shown(dest.rpartition(".")[0]) else argparse.SUPPRESS

    short = train.add_argument_group("shortcuts")
    for option, dest in _SHORTCUTS.items():
        short.add_argument(option, dest=dest, metavar="NAME", help=help_of(dest, f"= {flag(dest)}"))
    short.add_argument("--task.description", dest="task_description", metavar="TEXT", help="= --task-description")
    short.add_argument(
        "--frm-iterations",
        type=_int_at_least(0),
        default=None,
        metavar="I",
        help=help_of("frm.searches", "preference refinements of the formal reward (FRM^I): sets --frm.searches I+1"),
    )
    same_as: dict[type, str] = {}  # the first listed section of a class has its docs
    for name in sections:
        _add_section(train, getattr(defaults, name), name + ".", docs[name], same_as, shown, brief=not show_all)


def _option_of(setting: str) -> str:
    """The shortest option that sets dotted ``setting`` (``teacher.teacher``: ``--teacher``)."""
    return min([o for o, dest in _SHORTCUTS.items() if dest == setting] or [flag(setting)], key=len)


def _add_sweep(sub) -> None:
    sweep = _command(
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
    _preset_flag(
        grid, DEFAULT_PRESET, f"settings every trial starts from: {', '.join(PRESETS)} (default: {DEFAULT_PRESET})"
    )
    grid.add_argument("--steps", type=_int_at_least(1), default=None, help="= --set steps=N")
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
        type=_int_at_least(1),
        default=None,
        metavar="N",
        help="at most this many trials at once, e.g. for a provider's rate or budget (default: as many as fit)",
    )
    place.add_argument(
        "--torch-threads",
        type=_int_at_least(1),
        default=None,
        metavar="T",
        help="torch threads per trial (default: its CPUs)",
    )
    place.add_argument("--retry-failed", action="store_true", help="run failed trials again (from their checkpoints)")
    place.add_argument(
        "--status-every", type=float, default=30.0, metavar="S", help="seconds between status lines (default: 30)"
    )


def _option(argv: list[str], name: str) -> str | None:
    """The value of option ``name`` in ``argv`` (``--name V`` or ``--name=V``; the last one), else None."""
    value = None
    for i, arg in enumerate(argv):
        if arg == name and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(name + "="):
            value = arg.partition("=")[2]
    return value


def requested_preset(argv: list[str]) -> str:
    """The ``--preset`` named in ``argv`` (the defaults ``train --help`` shows), else the default preset."""
    value = _option(argv, "--preset")
    return value if value in PRESETS else DEFAULT_PRESET


def requested_method(argv: list[str]) -> str | None:
    """The ``--method`` named in ``argv`` (the sections ``train --help`` shows), else None."""
    value = _option(argv, "--method")
    return value if value in METHOD_SECTIONS else None


def requested_values(argv: list[str]) -> dict[str, str]:
    """The values ``argv`` gives the settings of :data:`SECTION_NEEDS` (``{"teacher.teacher": "vlm"}``): which of
    those sections ``train --help`` lists."""
    out = {}
    for setting, _ in SECTION_NEEDS.values():
        options = [flag(setting), *(o for o, dest in _SHORTCUTS.items() if dest == setting)]
        given = [v for v in (_option(argv, o) for o in options) if v is not None]
        if given:
            out[setting] = given[-1]
    return out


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
    parser = _Parser(
        prog="corerl",
        description=_wrap(
            "CoRe and its baselines: preference-aligned RL on MetaWorld and deformable tasks, with a reward program "
            "written by an LLM (the formal reward) plus a reward model learned from VLM preferences (the residual).",
            "",
        ),
        epilog=_EPILOG,
        formatter_class=_Formatter,
    )
    parser.add_argument(
        "--version", action="version", version=f"corerl {corerl_version()}", help="print corerl's version and exit"
    )
    sub = parser.add_subparsers(dest="command", title="commands", metavar="COMMAND", parser_class=_Parser)
    tasks = _command(
        sub,
        "tasks",
        "list the tasks",
        "The tasks: name, title and the paper's description of each, what the simulated VLM sees of it (its visible "
        "quantity) and where an episode starts.",
    )
    tasks.add_argument(
        "--all", action="store_true", help="also every other MetaWorld v3 task (each needs --task.description)"
    )
    _command(
        sub,
        "methods",
        "list the methods",
        "The methods: name, the paper-table row each reproduces and what it does.",
    )
    _add_train(sub, preset_name, method, show_all, values)
    evaluate = _command(
        sub,
        "eval",
        "evaluate a run's policy into a folder of its own (never rewrites the run's files), with a video",
        "Evaluate a run's policy (deterministic actions): success rate, mean return and a video, written to a "
        "folder of its own; the run's files are never rewritten.",
    )
    evaluate.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="the run folder (its latest checkpoint)")
    evaluate.add_argument("--episodes", type=_int_at_least(1), default=10, help="evaluation episodes (default: 10)")
    evaluate.add_argument(
        "--out", type=Path, default=None, metavar="DIR", help="result folder (default: RUN_DIR/eval/<time>)"
    )
    evaluate.add_argument(
        "--seed",
        type=_int_at_least(0),
        default=None,
        help="environment seed (default: the run's evaluation seed, seed + 1000003)",
    )
    export = _command(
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
    quality = _command(
        sub,
        "reward-quality",
        "each run's learned reward along held-out expert trajectories: rho with progress and a plot (Fig. 6)",
        "Each run's learned reward (formal, residual, their sum as trained; or the baseline's reward model), "
        "rebuilt from its checkpoint, along held-out successful expert trajectories: Spearman rho with true progress "
        "per method, mean +- std over seeds, and the normalised reward-vs-progress plot (paper Fig. 6).",
    )
    quality.add_argument(
        "run_dirs",
        type=Path,
        nargs="+",
        metavar="RUN_DIR",
        help="run folders (at their last checkpoint), a sweep folder, or folders holding runs",
    )
    quality.add_argument(
        "--episodes", type=_int_at_least(1), default=10, help="held-out expert episodes per task (default: 10)"
    )
    quality.add_argument("--out", type=Path, default=None, help="folder of reward_quality.png (default: the first)")
    heat = _command(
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
    heat.add_argument("--resolution", type=_int_at_least(2), default=15, help="grid points per axis (default: 15)")
    heat.add_argument("--out", type=Path, default=None, help="folder of the PNGs (default: the first given)")
    stats = _command(
        sub,
        "teacher-stats",
        "label quality of a teacher against true progress (paper Fig. 5)",
        "A labeler's correct / incorrect / no-preference shares on segment pairs of random and expert rollouts, "
        "and the Spearman rho of its per-frame scores with true progress (paper Fig. 5).",
        usage=_ANALYSIS_USAGE,
    )
    _rollout_flags(stats, pairs=1000)
    stats.add_argument("--segment", type=_int_at_least(1), default=20, help="segment length")
    stats.add_argument("--batch", type=_int_at_least(1), default=20, help="pairs per query session")
    _add_section(stats, HumanConfig(), "human.", (HumanConfig.__doc__ or "") + " Default --out with it: runs/.")
    frm = _command(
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
    frm.add_argument("--iterations", type=_int_at_least(1), default=5, help="searches")
    frm.add_argument("--candidates", type=_int_at_least(1), default=4, help="candidates per search")
    _add_section(frm, FormalConfig(), "frm.", FormalConfig.__doc__ or "")
    rrm = _command(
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
        type=_int_at_least(0),
        default=None,
        metavar="K",
        help="seed of the reward models' initialisation and minibatch order alone (default: --seed); the rollouts, "
        "labels and held-out trajectories stay those of --seed",
    )
    rrm.add_argument("--frame-size", type=_int_at_least(8), default=48, help="frame side the reward model consumes")
    _add_section(rrm, ResidualConfig(), "rrm.", ResidualConfig.__doc__ or "")
    bench = _command(
        sub,
        "bench",
        "benchmarks, each beside its baseline, printed as a ratio",
        "Benchmarks, each beside its baseline, printed with the ratio: sac (the update vs Stable-Baselines3's), "
        "profile (where one SAC step's time goes, each part beside its matmul FLOPs at this CPU's matmul rate), "
        "overhead (the loop around it), relabel, render, reward-model, memory, layout (concurrent single-thread "
        "runs vs one run on every thread) and learning (env-dense SAC on drawer-open, corerl vs SB3; the bench "
        "extra).",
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
        ],
        help="which benchmark",
    )
    bench.add_argument(
        "--steps",
        type=_int_at_least(1),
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
        type=_int_at_least(1),
        default=None,
        help="torch threads (overhead, reward-model: default 2; profile: 1; sac: only this count instead of 1 and 2)",
    )
    bench.add_argument("--json", action="store_true", help="sac, profile: print the result as JSON")
    bench.add_argument(
        "--repeats", type=_int_at_least(1), default=3, help="sac: runs per learner, taking turns (default 3)"
    )
    bench.add_argument(
        "--learners",
        type=_learners,
        default=None,
        help="sac: comma-separated subset of corerl,corerl-autograd,sb3,sbx (default: all)",
    )
    bench.add_argument("--seed", type=_int_at_least(0), default=0, help="seed of both learners (learning)")
    bench.add_argument(
        "--eval-every", type=_int_at_least(1), default=10_000, help="steps between evaluations (learning)"
    )
    bench.add_argument("--out", default="runs/bench-learning", help="folder of the runs and the plot (learning)")
    _add_sweep(sub)
    report = _command(
        sub,
        "report",
        "paper-style tables (mean ± std, IQM with 95% CI, steps to 80%, feedback and cost), one row per run, "
        "and learning curves",
        "Paper-style tables from run or sweep folders: success (or reward) mean ± std over seeds and IQM with a "
        "95 % stratified-bootstrap CI, steps to 80 %, labels, images, tokens, $, hours, and one row per run with "
        "its whole evaluation curve; runs whose settings differ are never pooled. Writes report.md, report.csv and "
        "a learning-curve PNG.",
    )
    report.add_argument(
        "run_dirs", type=Path, nargs="+", metavar="RUN_DIR", help="run folders, a sweep folder, or folders holding runs"
    )
    report.add_argument(
        "--out", type=Path, default=None, help="folder of report.md, report.csv, report.png (default: the first given)"
    )
    report.add_argument("--plot", type=Path, default=None, help="PNG path (default: OUT/report.png)")
    report.add_argument(
        "--by",
        default="",
        help="settings that split rows even where they are pooled by default, e.g. sac.update,torch_threads",
    )
    keep = _command(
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
    agree = _command(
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
        help="simulated or scripted (that offline teacher labels the stored pairs), or a folder holding "
        "preferences.sqlite (its labels matched by query id) (default: simulated)",
    )
    agree.add_argument(
        "--source", default=None, help="only the stored labels of this source (needed when the store holds several)"
    )
    agree.add_argument(
        "--task", default=None, help="task of the simulated teacher (default: the run's; needed without config.json)"
    )
    agree.add_argument("--json", action="store_true", help="print the result as JSON")
    return parser
