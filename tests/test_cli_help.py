"""Every command explains itself, and ``corerl train --help`` is honest: each section shows its own defaults (those
of the chosen preset's run) and the page lists the sections the chosen method reads."""

import argparse
import dataclasses
import json
import re
import subprocess
import sys

import pytest

from corerl import cli, cli_parser
from corerl.cli import main
from corerl.config import METHOD_SECTIONS, PRESET_DOCS, PRESETS, TrainConfig, field_specs, flag, to_json
from corerl.methods import method_names
from corerl.tasks import task_names


def _commands(parser: argparse.ArgumentParser) -> argparse._SubParsersAction:
    return next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))


def _train_parser(preset_name: str, method: str | None = None, show_all: bool = True) -> argparse.ArgumentParser:
    return _commands(cli_parser.build_parser(preset_name, method, show_all)).choices["train"]


def _flat(tree: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in tree.items():
        out.update(_flat(value, f"{prefix}{key}.") if isinstance(value, dict) else {prefix + key: value})
    return out


def _help_of(capsys, *argv) -> str:
    with pytest.raises(SystemExit) as done:
        main(["train", *argv, "--help"])
    assert done.value.code == 0
    return capsys.readouterr().out


def help_defaults(preset_name: str) -> dict:
    """``{dotted path: default}`` as ``corerl train --preset NAME --help-all`` shows them (--task and --method are
    required and show none)."""
    shown, settings = {}, _flat(json.loads(to_json(TrainConfig())))
    for action in _train_parser(preset_name)._actions:
        match = re.search(r"\(default: (.*?)(?:; [^;]*)?\)$", action.help or "")
        if match and action.dest in settings:
            shown[action.dest] = json.loads(match.group(1))
    return shown


@pytest.mark.parametrize("preset_name", list(PRESETS))
def test_help_defaults_are_the_values_the_run_records(preset_name, capsys):
    args = _train_parser(preset_name).parse_args(["--preset", preset_name])
    recorded = _flat(json.loads(to_json(cli.resolve_train_config(args)[0])))  # what Trainer writes to config.json
    required = {"task", "method"}
    assert help_defaults(preset_name) == {k: v for k, v in recorded.items() if k not in required}
    text = _help_of(capsys, "--preset", preset_name, "--help-all")
    for path in recorded:
        assert flag(path) in text
    assert f"Defaults shown: --preset {preset_name}'s" in " ".join(text.split())


def test_baseline_sections_show_their_own_defaults(capsys):
    parser = _train_parser("metaworld")
    helps = {a.dest: a.help for a in parser._actions}
    assert "(default: 21000;" in helps["prefvlm.max_feedback"]
    assert "(default: 40;" in helps["rlvlmf.queries_per_session"]
    assert '(default: "mlp")' in helps["prefvlm.architecture"]
    assert "(default: 0.0;" in helps["erlvlm.kl_weight"]
    assert "(default: 5.0;" in helps["rrm.kl_weight"]
    quick = {a.dest: a.help for a in _train_parser("quick")._actions}
    assert "(default: 2400;" in quick["prefvlm.max_feedback"] and "(default: 30000;" in quick["steps"]


def test_help_lists_the_choices_and_describes_the_presets(capsys):
    text = " ".join(_help_of(capsys, "--help-all").split())
    for name in (*task_names(), *method_names(), *PRESETS):
        assert name in text
    for doc in PRESET_DOCS.values():
        assert doc in text
    brief = " ".join(_help_of(capsys).split())  # the short page: the methods and presets, `corerl tasks` for tasks
    assert all(name in brief for name in (*method_names(), *PRESETS)) and "see `corerl tasks`" in brief
    assert set(PRESET_DOCS) == set(PRESETS)
    assert "--scene.start {near,metaworld}" in text
    assert "--rrm.architecture {cnn,resnet18,mlp}" in " ".join(_help_of(capsys, "--method", "core").split())
    assert "--rating.classes {2,3}" in " ".join(_help_of(capsys, "--method", "erl-vlm").split())


def _headings(text: str) -> set[str]:
    """The section groups a help page lists (``--sac.*``, ``--teacher.provider.*``, ...)."""
    return set(re.findall(r"^(--[a-z_.-]+\.\*)  ", text, re.M))  # a heading: two spaces, then what it is


RUN = {"--scene.*", "--sac.*", "--log.*"}


@pytest.mark.parametrize(
    "argv, sections",
    [
        ([], RUN),
        (["--method", "env-dense"], RUN),
        (["--method", "core"], RUN | {"--core.*", "--teacher.*", "--frm.*", "--rrm.*"}),
        (
            ["--method", "core", "--teacher", "vlm"],
            RUN | {"--core.*", "--teacher.*", "--teacher.provider.*", "--frm.*", "--rrm.*"},
        ),
        (
            ["--method=core", "--teacher.teacher", "human"],
            RUN | {"--core.*", "--teacher.*", "--human.*", "--frm.*", "--rrm.*"},
        ),
        (["--method", "eureka", "--proposer", "llm"], RUN | {"--frm.*", "--frm.provider.*", "--codegen.*"}),
        (["--method", "rl-vlm-f"], RUN | {"--pebble.*", "--rlvlmf.*", "--teacher.*"}),
        (["--method", "prefvlm"], RUN | {"--pebble.*", "--prefvlm.*", "--similarity.*"}),
        (["--method", "clip-score"], RUN | {"--clip-score.*"}),
    ],
)
def test_train_help_lists_the_sections_the_method_reads(argv, sections, capsys):
    text = _help_of(capsys, *argv)
    assert _headings(text) == sections
    assert ("--teacher NAME" in text) == ("--teacher.*" in sections)  # a shortcut where the setting it sets is
    assert ("--vlm-provider NAME" in text) == ("--teacher.provider.*" in sections)
    assert ("--frm-iterations I" in text) == ("--frm.*" in sections)


def test_a_baseline_section_listed_alone_has_its_own_docs(capsys):
    text = " ".join(_help_of(capsys, "--method", "rl-vlm-f").split())  # --rrm.* is not listed: --rlvlmf.* explains
    assert "see there" not in text and "--rlvlmf.segment INT Segment length in steps. (default: 1; >= 1)" in text
    assert "see there" in _help_of(capsys, "--help-all")


def test_the_method_help_follows_method_sections(monkeypatch, capsys):
    # a section a method starts to read (as `core` will for CoRe's fusion settings) is listed with no other change
    monkeypatch.setitem(METHOD_SECTIONS, "core", (*METHOD_SECTIONS["core"], "codegen"))
    assert "--codegen.*" in _headings(_help_of(capsys, "--method", "core"))


def test_the_core_help_is_under_200_lines_and_help_all_lists_every_section(monkeypatch, capsys):
    for columns in (80, 120):
        monkeypatch.setenv("COLUMNS", str(columns))
        lines = _help_of(capsys, "--method", "core").splitlines()
        assert len(lines) < 200 and max(map(len, lines)) <= columns
    brief = _help_of(capsys, "--method", "core")
    assert "--teacher.noise-scale" not in brief and "(14 more: --help-all)" in brief  # the calibration knobs
    assert "--teacher.noise-scale" in _help_of(capsys, "--method", "core", "--help-all")
    every = {
        f"{flag(name)}.*" for name, spec in field_specs(TrainConfig).items() if dataclasses.is_dataclass(spec.kind)
    }
    every |= {"--teacher.provider.*", "--frm.provider.*"}
    assert _headings(_help_of(capsys, "--help-all")) == every


def test_help_fits_the_terminal(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "80")
    lines = _help_of(capsys, "--help-all").splitlines()
    assert len(lines) < 700  # every config field of every section, each named once (641 at 0.2.0)
    assert max(map(len, lines)) <= 80
    n_flags = sum(not dataclasses.is_dataclass(s.kind) for s in field_specs(TrainConfig).values())
    assert n_flags > 10


def test_a_train_without_task_or_method_names_the_choices(monkeypatch, tmp_path, capsys):
    monkeypatch.chdir(tmp_path)
    for argv, needed, listed in (
        ([], "--task and --method", [*task_names(), *method_names()]),
        (["--task", "metaworld/hammer", "--preset", "smoke"], "--method", method_names()),
        (["--method", "core"], "--task", task_names()),
    ):
        assert main(["train", *argv]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"corerl: error: corerl train needs {needed} (or --config ")
        assert all(name in err for name in listed)
    assert list(tmp_path.iterdir()) == []  # nothing was started


# -- every command -------------------------------------------------------------------------------------------------


def test_corerl_alone_and_its_help_list_every_command_with_what_it_does(capsys):
    commands = _commands(cli_parser.build_parser())
    summaries = {a.dest: a.help for a in commands._choices_actions}
    assert set(summaries) == set(commands.choices) and len(summaries) == 15
    assert main([]) == 0
    bare = capsys.readouterr().out
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0 and capsys.readouterr().out == bare
    flat = " ".join(bare.split())
    for name, summary in summaries.items():
        assert summary and f"{name} {summary.replace('%%', '%')}".split()[0] in flat
        assert " ".join(summary.replace("%%", "%").split()) in flat
    assert "95% CI" in flat  # the report's help holds a % sign (once a traceback)


@pytest.mark.parametrize("command", sorted(_commands(cli_parser.build_parser()).choices))
def test_every_command_explains_itself_and_each_of_its_flags(command, capsys):
    parser = _commands(cli_parser.build_parser(show_all=True)).choices[command]
    assert parser.description and len(parser.description.split()) >= 4
    for action in parser._actions:
        assert action.help and action.help.strip(), (command, action.dest)
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: corerl {command}") and " ".join(parser.description.split()) in " ".join(
        text.split()
    )


def test_the_console_command_helps_and_names_its_version():
    from importlib.metadata import version

    for argv in ([], ["--help"], ["report", "--help"]):
        done = subprocess.run([sys.executable, "-m", "corerl", *argv], capture_output=True, text=True, timeout=120)
        assert done.returncode == 0 and done.stderr == "" and "usage: corerl" in done.stdout, done.stderr
    done = subprocess.run([sys.executable, "-m", "corerl", "--version"], capture_output=True, text=True, timeout=120)
    assert (done.returncode, done.stdout) == (0, f"corerl {version('corerl')}\n")
