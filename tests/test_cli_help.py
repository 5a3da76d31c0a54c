"""``corerl train --help`` is honest: each section shows its own defaults (those of the chosen preset's run)."""

import argparse
import dataclasses
import json
import re

import pytest

from corerl import cli, cli_parser
from corerl.cli import main
from corerl.config import PRESET_DOCS, PRESETS, TrainConfig, field_specs, flag, to_json
from corerl.errors import CorerlError
from corerl.methods import method_names
from corerl.tasks import task_names


def _train_parser(preset_name: str) -> argparse.ArgumentParser:
    parser = cli_parser.build_parser(preset_name)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["train"]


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
    """``{dotted path: default}`` as ``corerl train --preset NAME --help`` shows them."""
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
    assert help_defaults(preset_name) == recorded  # every setting has a flag showing this preset's value
    text = _help_of(capsys, "--preset", preset_name)
    for path in recorded:
        assert flag(path) in text
    assert f"defaults shown are those of --preset {preset_name}" in " ".join(text.split())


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
    text = " ".join(_help_of(capsys).split())
    for name in (*task_names(), *method_names(), *PRESETS):
        assert name in text
    for doc in PRESET_DOCS.values():
        assert doc in text
    assert set(PRESET_DOCS) == set(PRESETS)
    assert "--rrm.architecture {cnn,resnet18,mlp}" in text and "--rating.classes {2,3}" in text
    assert "--scene.start {near,metaworld}" in text


def test_help_is_short_and_fits_the_terminal(monkeypatch, capsys):
    monkeypatch.setenv("COLUMNS", "80")
    lines = _help_of(capsys).splitlines()
    assert len(lines) < 580  # every config field of every section, each named once
    assert max(map(len, lines)) <= 80
    n_flags = sum(not dataclasses.is_dataclass(s.kind) for s in field_specs(TrainConfig).values())
    assert n_flags > 10


class _Stop(CorerlError):
    pass


def test_a_bare_train_says_what_it_will_run(monkeypatch, tmp_path, capsys):
    import corerl.trainer

    def stop(*args, **kwargs):
        raise _Stop("stopped by the test")

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(corerl.trainer, "Trainer", stop)
    assert main(["train"]) == 2
    first = capsys.readouterr().err.splitlines()[0]
    assert "env-dense on metaworld/drawer-open" in first and "--preset metaworld" in first
    assert "500,000 steps" in first and "3.5 h" in first
    assert main(["train", "--preset", "smoke"]) == 2
    assert "no --task" not in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # nothing was created before the (stopped) trainer
