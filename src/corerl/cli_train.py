"""``corerl train``'s parser: one flag per config field, help listing the sections a method reads with the chosen
preset's defaults, and the look-ahead at ``argv`` (preset, method, values) that decides what the help lists."""

from __future__ import annotations

import argparse
import dataclasses
import re
import textwrap
from pathlib import Path

from corerl.cli_flags import (
    ADVANCED,
    add_command,
    add_flag,
    add_section,
    first_sentence,
    help_width,
    int_at_least,
    wrap_text,
)
from corerl.config import (
    METHOD_SECTIONS,
    PRESET_DOCS,
    PRESETS,
    RUN_SECTIONS,
    SECTION_NEEDS,
    TrainConfig,
    field_docs,
    field_specs,
    flag,
    method_sections,
    preset,
)

DEFAULT_PRESET = "metaworld"
_SHORTCUTS = {
    "--teacher": "teacher.teacher",
    "--proposer": "frm.proposer",
    "--vlm-provider": "teacher.provider.provider",
    "--vlm-model": "teacher.provider.model",
    "--llm-provider": "frm.provider.provider",
    "--llm-model": "frm.provider.model",
}
"""``corerl train``'s short flags and the setting each sets."""


def _train_epilog(name: str, method: str | None, show_all: bool, unlisted: dict[str, str]) -> str:
    lines = ["presets (--preset NAME):"]
    lines += [
        textwrap.fill(
            PRESET_DOCS.get(p, "") if show_all else re.split(r"[:;]", PRESET_DOCS.get(p, ""))[0],
            help_width(),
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
    return "\n".join([*lines, "", wrap_text(note, "")])


def preset_flag(group, default: str | None, help_text: str) -> None:
    """``--preset NAME`` (one of :data:`~corerl.config.PRESETS`) in ``group``."""
    group.add_argument("--preset", default=default, choices=list(PRESETS), metavar="NAME", help=help_text)


def add_train(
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

    train = add_command(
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
    preset_flag(run, None, f"named settings to start from (listed below; default: {DEFAULT_PRESET})")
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
            add_flag(run, name, spec, getattr(defaults, name), text, shown=not hide)

    def help_of(dest: str, text: str) -> str:  # a shortcut is listed where the section it sets is
        return text if shown(dest.rpartition(".")[0]) else argparse.SUPPRESS

    short = train.add_argument_group("shortcuts")
    for option, dest in _SHORTCUTS.items():
        short.add_argument(option, dest=dest, metavar="NAME", help=help_of(dest, f"= {flag(dest)}"))
    short.add_argument("--task.description", dest="task_description", metavar="TEXT", help="= --task-description")
    short.add_argument(
        "--frm-iterations",
        type=int_at_least(0),
        default=None,
        metavar="I",
        help=help_of("frm.searches", "preference refinements of the formal reward (FRM^I): sets --frm.searches I+1"),
    )
    same_as: dict[type, str] = {}  # the first listed section of a class has its docs
    for name in sections:
        add_section(train, getattr(defaults, name), name + ".", docs[name], same_as, shown, brief=not show_all)


def _option_of(setting: str) -> str:
    """The shortest option that sets dotted ``setting`` (``teacher.teacher``: ``--teacher``)."""
    return min([o for o, dest in _SHORTCUTS.items() if dest == setting] or [flag(setting)], key=len)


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
