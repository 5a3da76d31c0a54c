"""CoRe end to end on the smoke budget: run folder contents, ablations, exact resume without repeated queries."""

import csv
import json
import shutil

import torch

from corerl.config import apply_overrides, preset
from corerl.preferences import PreferenceStore
from corerl.trainer import Trainer


def _smoke(**kw):
    return apply_overrides(preset("smoke"), {"task": "metaworld/drawer-open", "method": "core", **kw})


def test_core_run_folder_holds_programs_labels_curves_summary(tmp_path):
    run = tmp_path / "core"
    summary = Trainer(_smoke(), run).run()
    lines = [json.loads(x) for x in (run / "formal" / "search.jsonl").read_text().splitlines()]
    candidates = [x for x in lines if "status" in x]
    assert len(candidates) == 2 * 3  # 2 candidates x 3 searches (F_c, then F_p at 500 and 1000)
    assert sum(c["fc"] is not None for c in candidates) == 2 and sum(c["fp"] is not None for c in candidates) == 4
    assert all((run / "formal" / c["file"]).exists() for c in candidates)
    assert (run / "formal" / "best.py").read_text().startswith("import numpy")
    assert len(PreferenceStore(run / "preferences.sqlite")) == 12
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert rows[-1]["labels"] == "12" and float(rows[-1]["formal_return"]) != 0.0
    assert summary["labels"] == 12 and summary["offline_stand_ins"] == ["teacher", "proposer"]
    assert summary["teacher"] == "simulated-vlm-video" and summary["formal_searches"] == 3
    assert float(rows[-1]["residual_return"]) != 0.0
    from corerl.cli import main

    assert main(["eval", str(run), "--episodes", "1"]) == 0
    (result,) = (run / "eval").glob("*/eval.json")  # in a folder of its own
    assert json.loads(result.read_text())["step"] == 1000


def test_residual_column_is_relabelled_within_the_clip(tmp_path):
    # the scripted (oracle) teacher: its labels train a non-zero residual reward from random-action segments
    trainer = Trainer(_smoke(steps=500, teacher={"teacher": "scripted"}), tmp_path / "r")
    trainer.run()
    column = trainer.buffer.rewards[: trainer.buffer.size, trainer.buffer.reward_index("residual")]
    assert column.abs().max() <= 0.5 and column.abs().sum() > 0
    expected = trainer.sources["residual"](torch.arange(trainer.buffer.size).numpy())
    assert torch.allclose(column, torch.as_tensor(expected, dtype=column.dtype))


def test_ablations_store_only_their_components(tmp_path):
    for method, has_formal, has_residual in (("frm", True, False), ("rrm", False, True), ("rrm-no-imp", False, True)):
        trainer = Trainer(_smoke(method=method, steps=500), tmp_path / method)
        summary = trainer.run()
        assert ("formal" in trainer.buffer.reward_names) == has_formal
        assert ("residual" in trainer.sources) == has_residual
        if method == "rrm-no-imp":
            assert summary["kl_weight"] == 0.0
        assert summary["labels"] > 0


def test_killed_core_run_resumes_with_same_labels_program_and_no_repeated_queries(tmp_path):
    config = _smoke(steps=1500, checkpoint_every=1000)
    full = Trainer(config, tmp_path / "full")
    full.run(until=500)
    saved = tmp_path / "at500.pt"
    shutil.copy(full.run_dir / "checkpoints" / "latest.pt", saved)
    full.run(until=1000)  # labels of the session at 750 and the F_p search at 1000 happen after that checkpoint
    shutil.copytree(full.run_dir, tmp_path / "part")  # the folder of a run killed here, before the step-1000
    shutil.copy(saved, tmp_path / "part" / "checkpoints" / "latest.pt")  # checkpoint was written
    full.run()
    labelled_before = len(PreferenceStore(tmp_path / "part" / "preferences.sqlite"))

    resumed = Trainer(config, tmp_path / "part", resume=True)
    assert resumed.step == 500
    teacher = resumed.modules["residual"].teacher
    asked = []
    original = teacher.label
    teacher.label = lambda pairs: (asked.extend(pairs), original(pairs))[1]
    resumed.run()
    assert asked == []  # every pair of the replayed session was found in the store by its query id
    assert len(PreferenceStore(tmp_path / "part" / "preferences.sqlite")) == labelled_before == 12

    def labels(run):
        return [(p.query_id, pref.y) for p, pref in PreferenceStore(run / "preferences.sqlite").items()]

    assert labels(tmp_path / "full") == labels(tmp_path / "part")
    assert full.modules["formal"].search.best.id == resumed.modules["formal"].search.best.id
    for a, b in zip(full.sac.actor.parameters(), resumed.sac.actor.parameters(), strict=True):
        assert torch.equal(a, b)
