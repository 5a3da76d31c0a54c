"""Help formatting and the flags generated from the config dataclasses, shared by every ``corerl`` subcommand."""

from __future__ import annotations

import argparse
import dataclasses
import json
import re
import shutil
import sys
import textwrap
from collections.abc import Callable

from corerl.config import (
    FormalConfig,
    LogConfig,
    ResidualConfig,
    SACConfig,
    TeacherConfig,
    TrainConfig,
    field_docs,
    field_specs,
    flag,
)

ADVANCED: dict[type, frozenset[str]] = {
    TrainConfig: frozenset({"reward_batch", "buffer_capacity", "video_size", "progress_bar", "retain_freed_memory"}),
    SACConfig: frozenset({"alpha_lr", "init_temperature", "tau", "target_update_every", "log_std_min", "log_std_max"}),
    TeacherConfig: frozenset(
        {"noise_scale", "threshold_scale", "image_noise_scale", "image_threshold_scale", "not_started", "depth_weight"}
        | {"confusions", "score_noise", "score_step"}
        | {"beta", "gamma", "eps_mistake", "eps_skip", "eps_equal"}
    ),
    FormalConfig: frozenset({"init_eval_episodes", "candidate_seeds", "feedback_episodes", "cpu_s", "memory_mb"}),
    LogConfig: frozenset({"wandb_entity", "wandb_mode"}),
    ResidualConfig: frozenset(
        {"importance_temperature", "max_epochs", "early_stop_accuracy", "augment_shift", "weight_decay"}
        | {"label_smoothing"}
    ),
}
"""Settings ``train --help`` leaves to ``--help-all`` (the simulated and scripted teachers' calibration, SAC's and
the reward models' finer knobs, the sandbox limits): accepted all the same."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2 (no usage dump)."""

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        sys.stderr.write(f"corerl: error: {message}\n")
        raise SystemExit(2)


class Formatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions kept as written (pre-wrapped); a flag too long for the help column starts its help on its own
    line (two spaces after it), the rest in the column."""

    def __init__(self, prog: str) -> None:
        super().__init__(prog, max_help_position=34, width=help_width())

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


def help_width() -> int:
    """Columns of the help: the terminal's, within 60 to 118."""
    return max(60, min(shutil.get_terminal_size().columns, 120) - 2)


def _heading(name: str, note: str) -> str:
    """A help group's title: its flags' prefix and what the section is, wrapped (argparse adds the colon)."""
    return textwrap.fill(f"{name}  {note.rstrip('.')}", help_width(), subsequent_indent="    ", break_on_hyphens=False)


def wrap_text(text: str, indent: str = "  ") -> str:
    """``text`` wrapped to :func:`help_width`, every line indented by ``indent``."""
    return textwrap.fill(text, help_width(), initial_indent=indent, subsequent_indent=indent, break_on_hyphens=False)


def add_command(sub, name: str, summary: str, description: str | None = None, **kwargs) -> argparse.ArgumentParser:
    """Subcommand ``name``: ``summary`` in ``corerl --help``'s list, ``description`` (default: the summary) atop its
    own ``--help``."""
    text = description or summary[0].upper() + summary[1:] + "."
    kwargs.setdefault("formatter_class", Formatter)
    return sub.add_parser(name, help=summary.replace("%", "%%"), description=wrap_text(text, ""), **kwargs)


def int_at_least(low: int):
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


def add_section(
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
            add_flag(group, prefix + name, spec, default, text, shown=listed and name not in advanced)
    for name in nested:
        add_section(parser, getattr(section, name), f"{prefix}{name}.", field_docs(cls)[name], same_as, shown, brief)


_SENTENCE_END = re.compile(r"(?<=[.!?])(?<!e\.g\.)(?<!i\.e\.)(?<!\bvs\.)\s+")


def first_sentence(doc: str) -> str:
    """The first sentence of a field's docstring (what ``train --help`` shows; ``--help-all``: the whole text)."""
    return _SENTENCE_END.split(" ".join(doc.split()), maxsplit=1)[0]


def add_flag(group, path: str, spec, default, doc: str, metavar: str | None = None, shown: bool = True) -> None:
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
