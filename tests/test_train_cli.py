import csv
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from corerl.cli import main
from corerl.config import apply_overrides, preset
from corerl.train import Trainer


def _smoke(**kw):
    return apply_overrides(preset("smoke"), {"task": "metaworld/drawer-open", **kw})


def test_cli_lists_tasks_and_methods(capsys):
    assert main(["tasks"]) == 0
    out = capsys.readouterr().out
    assert len(out.strip().splitlines()) == 10 and "metaworld/peg-insert" in out and "deformable/pass-water" in out
    assert main(["methods"]) == 0
    out = capsys.readouterr().out
    assert "env-dense" in out and "env-sparse" in out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["train", "--task", "nope"], "valid tasks: metaworld/soccer"),
        (["train", "--method", "nope"], "valid methods: core, frm, rrm"),
        (["train", "--steps", "abc"], "invalid int value"),
        (["train", "--steps", "-5"], "steps must be > 0"),
        (["train", "--preset", "nope"], "invalid choice"),
        (["train", "--teacher", "nope"], "valid: simulated, scripted, vlm"),
        (["train", "--proposer", "gpt"], "valid: offline, llm"),
        (["train", "--vlm-provider", "acme"], "valid: openai, gemini, vllm"),
        (["train", "--method", "core", "--teacher", "vlm", "--vlm-provider", "openai"], "OPENAI_API_KEY"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message):
    env = {k: v for k, v in os.environ.items() if k != "OPENAI_API_KEY"}
    done = subprocess.run([sys.executable, "-m", "corerl", *argv], capture_output=True, text=True, timeout=120, env=env)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in done.stderr


def test_train_writes_the_run_folder(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--preset", "smoke", "--out", str(run), "--video", "--video-size", "64"]) == 0
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    assert [int(r["step"]) for r in rows] == [500, 1000]
    assert {"success", "eval_success", "return", "steps_per_s"} <= set(rows[0])
    assert rows[-1]["eval_success"] in ("0.0", "1.0")
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 1000 and summary["method"] == "env-dense"
    assert (run / "videos" / "final.mp4").stat().st_size > 1000
    config = json.loads((run / "config.json").read_text())
    assert config["sac"]["hidden_units"] == 32 and config["task"] == "metaworld/drawer-open"
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    assert (run / "eval_step1000.json").exists()


@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_resume_continues_exactly(tmp_path, precision):
    sac = {"sac": {"precision": precision}}
    full = Trainer(_smoke(steps=1500, **sac), tmp_path / "full")
    full.run()
    part = Trainer(_smoke(steps=1500, **sac), tmp_path / "part")
    part.run(until=1000)  # a "killed" run: its last checkpoint is at step 1000
    resumed = Trainer(_smoke(steps=1500, **sac), tmp_path / "part", resume=True)
    assert resumed.step == 1000
    resumed.run()
    for a, b in zip(full.sac.actor.parameters(), resumed.sac.actor.parameters(), strict=True):
        assert torch.equal(a, b)

    def rows(p):
        return [(r["step"], r["return"], r["critic_loss"]) for r in csv.DictReader((p / "metrics.csv").open())]

    assert rows(tmp_path / "full") == rows(tmp_path / "part")


def test_cli_resume_after_a_kill(tmp_path):
    run = tmp_path / "killed"
    cmd = [sys.executable, "-m", "corerl", "train", "--preset", "smoke", "--steps", "2000", "--out", str(run)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    while not (run / "checkpoints" / "latest.pt").exists() and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(0.5)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert main(["train", "--resume", str(run)]) == 0
    steps = [int(r["step"]) for r in csv.DictReader((run / "metrics.csv").open())]
    assert steps == list(range(500, 2001, 500))
    assert json.loads((run / "summary.json").read_text())["steps"] == 2000


@pytest.mark.parametrize("command", ["train", "teacher-stats", "frm", "rrm", "report", "bench", "eval"])
def test_every_help_page_renders(command, capsys):
    with pytest.raises(SystemExit) as done:
        main([command, "--help"])
    assert done.value.code == 0 and "usage: corerl" in capsys.readouterr().out


def test_refuses_to_overwrite_a_run(tmp_path):
    Trainer(_smoke(steps=500), tmp_path / "r").run()
    assert main(["train", "--preset", "smoke", "--out", str(tmp_path / "r")]) == 2
