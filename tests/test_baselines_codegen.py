"""Eureka, Text2Reward and CLIP Score: offline runs, the LLM paths through the fake server, the CLIP reward."""

import io
import json
import math

import numpy as np
import pytest
import torch

from corerl.cli import main
from corerl.config import apply_overrides, preset
from corerl.errors import ConfigError
from corerl.modules.clip_score import clip_reward
from corerl.rewards.text_feedback import critique
from corerl.tasks import environment_source, task_names
from corerl.trainer import Trainer
from tests.fake_openai import FakeOpenAI
from tests.tiny_clip import make_tiny_clip

GOOD = """```python
import numpy as np
def reward_function(observation, action, target_pos):
    hand_pos = observation[0:3]
    cube_pos = observation[4:7]
    reach_temperature = 0.1
    place_temperature = 0.2
    reach = 0.5 * np.exp(-np.linalg.norm(hand_pos - cube_pos) / reach_temperature)
    place = 0.5 * np.exp(-np.linalg.norm(cube_pos - target_pos) / place_temperature)
    return reach + place, {"reach": reach, "place": place}
```"""
BROKEN = """```python
def reward_function(observation, action, target_pos)
    return 0.0, {}
```"""


def _smoke(method, **kw):
    return apply_overrides(preset("smoke"), {"task": "metaworld/sweep-into", "method": method, **kw})


@pytest.mark.parametrize("method", ["eureka", "text2reward"])
def test_codegen_baselines_run_offline_and_keep_every_program_with_its_score(method, tmp_path):
    summary = Trainer(_smoke(method), tmp_path / "r").run()
    assert summary["formal_searches"] == 3 and summary["offline_stand_ins"] == ["proposer"]
    # 2 candidates per search; the incumbent is not retrained, so 2 new trainings of 200 steps per search
    assert summary["fc_env_steps"] == 3 * 2 * 200 and summary["fc_score"] == "eval"
    assert summary["env_steps_total"] == 1000 + 1200
    rows = [json.loads(line) for line in (tmp_path / "r" / "formal" / "search.jsonl").read_text().splitlines()]
    candidates = [r for r in rows if "id" in r]
    assert {r["iteration"] for r in candidates} == {0, 1, 2}
    assert all(r["fc"] is not None for r in candidates if r["status"] == "ok")
    assert all((tmp_path / "r" / "formal" / r["file"]).exists() for r in candidates)
    assert summary["tokens"] == 0 and summary["cost_usd"] == 0.0 and summary["labels"] == 0


def test_eureka_sees_the_environment_source_without_its_reward():
    for name in task_names():
        source = environment_source(name)
        if name.startswith("metaworld/"):
            assert "def _get_pos_objects" in source and "def _get_obs" in source
            assert "compute_reward" not in source.replace("the reward and the success check", "")
            assert "def evaluate_state" not in source
        else:
            assert "def _observation" in source and "def step" not in source and "def _result" not in source


def _llm(server):
    return {"provider": "vllm", "base_url": server.url, "model": "fake-llm", "backoff_s": 0.01,
            "price_input_per_mtok": 1.0, "price_output_per_mtok": 2.0}  # fmt: skip


@pytest.mark.parametrize("method", ["eureka", "text2reward"])
def test_llm_prompts_carry_the_context_and_a_broken_candidates_error(method, tmp_path):
    server = FakeOpenAI(lambda body: [BROKEN, GOOD] if len(server.requests) == 1 else GOOD)
    try:
        config = _smoke(method, frm={"proposer": "llm", "provider": _llm(server), "searches": 2})
        summary = Trainer(config, tmp_path / "r").run()
    finally:
        server.close()
    first, second = server.requests[0]["messages"], server.requests[1]["messages"]
    if method == "eureka":
        assert "def _get_pos_objects" in first[1]["content"] and "_target_pos" in first[1]["content"]
        assert "task_score" in second[-1]["content"]  # the reward reflection's statistics
    else:
        assert "class Environment:" in first[1]["content"] and "self.hand_pos" in first[1]["content"]
        assert "evaluation episodes" in second[-1]["content"]  # the offline critique
    assert "rejected" in second[-1]["content"] and "syntax" in second[-1]["content"].lower()
    assert summary["llm_tokens"] == 120 * len(server.requests) and summary["cost_usd"] > 0
    assert summary["offline_stand_ins"] == []


def test_text2reward_asks_a_person_and_feeds_their_words_back(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr("sys.stdin", io.StringIO("the gripper never closes on the cube\n\n"))
    server = FakeOpenAI(lambda body: GOOD)
    try:
        config = _smoke(
            "text2reward",
            frm={"proposer": "llm", "provider": _llm(server), "searches": 2, "candidates": 1},
            codegen={"feedback": "human"},
            video_size=64,
            steps=300,  # the feedback is read in the search, before the SAC training that follows it
        )
        Trainer(config, tmp_path / "r").run()
    finally:
        server.close()
    assert "the gripper never closes on the cube" in server.requests[-1]["messages"][-1]["content"]
    err = capsys.readouterr().err
    video = err.split(" is in ")[1].split("\n")[0]
    assert video.endswith("rollout.mp4") and (tmp_path / "r").exists()
    monkeypatch.setattr("sys.stdin", io.StringIO(""))
    with pytest.raises(ConfigError, match="no feedback"):
        frm = {"searches": 2, "candidates": 1}
        config = _smoke("text2reward", codegen={"feedback": "human"}, frm=frm, video_size=64)
        Trainer(config, tmp_path / "q").run()


def test_offline_critique_names_what_to_change():
    assert "hardly gets to the object" in critique(0.0, 0.05, 0.1, 3)
    assert "never finishes" in critique(0.0, 0.4, 0.6, 3)
    assert "solved the task 2 times" in critique(2 / 3, 0.9, 1.0, 3)


# -- CLIP Score ------------------------------------------------------------------------------------------------
def test_clip_reward_is_cosine_similarity_and_the_baseline_projection():
    rng = np.random.default_rng(0)
    x = torch.nn.functional.normalize(torch.as_tensor(rng.normal(size=(5, 8))), dim=-1)
    g, b = (torch.nn.functional.normalize(torch.as_tensor(rng.normal(size=8)), dim=0) for _ in range(2))
    cos = torch.nn.functional.cosine_similarity
    assert torch.allclose(clip_reward(x, g, b, 0.0), cos(x, g.unsqueeze(0)))  # alpha 0: the plain CLIP score
    # alpha 1 sees only the direction g - b: a step away from g orthogonal to it costs nothing ...
    e = torch.as_tensor(rng.normal(size=8))
    e = e - (e @ (g - b)) / (g - b).pow(2).sum() * (g - b)
    assert math.isclose(float(clip_reward((g + e).unsqueeze(0), g, b, 1.0)[0]), 1.0, abs_tol=1e-9)
    # ... while at alpha 0.5 it costs a quarter of the plain score's |e|^2 / 2
    expected = 1 - 0.125 * float(e.pow(2).sum())
    assert math.isclose(float(clip_reward((g + e).unsqueeze(0), g, b, 0.5)[0]), expected, abs_tol=1e-9)
    # the baseline itself lies on that direction: every alpha gives cos(b, g) = g . b for unit vectors
    for alpha in (0.0, 0.5, 1.0):
        assert math.isclose(float(clip_reward(b.unsqueeze(0), g, b, alpha)[0]), float(g @ b), abs_tol=1e-9)
    assert math.isclose(float(clip_reward(g.unsqueeze(0), g, b, 0.3)[0]), 1.0)


def test_clip_score_without_a_checkpoint_exits_2_with_one_line(tmp_path, capsys):
    code = main(
        [
            "train",
            "--preset",
            "smoke",
            "--task",
            "metaworld/drawer-open",
            "--method",
            "clip-score",
            "--out",
            str(tmp_path / "r"),
        ]
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "--clip-score.checkpoint" in err[0]


def test_clip_score_runs_on_a_random_tiny_clip(tmp_path):
    model = make_tiny_clip(tmp_path / "clip")
    trainer = Trainer(_smoke("clip-score", clip_score={"checkpoint": str(model)}), tmp_path / "r")
    summary = trainer.run()
    assert summary["clip_frames_scored"] == 1000 and summary["critic_resets"] == 1
    col = trainer.buffer.reward_index("clip")
    rewards = trainer.buffer.rewards[: trainer.buffer.size, col]
    assert (rewards.abs() <= 1 + 1e-5).all() and rewards.std() > 0  # cosine similarities, not a constant
    # the stored reward is the frames' CLIP score (baseline weight 0: the cosine of frame and task text), computed
    # here with transformers itself on the same frames, re-rendered from the buffer's simulator states at
    # the configured size (the tiny model's 32 px)
    import torch
    from transformers import CLIPModel, CLIPProcessor

    clip = CLIPModel.from_pretrained(model, local_files_only=True).eval()
    processor = CLIPProcessor.from_pretrained(model, local_files_only=True)
    size = trainer.config.clip_score.image_size
    buf, rows = trainer.buffer, np.array([0, 1, 300, 600, 999])  # frames that differ
    frames = [
        trainer.renderer().render_state(sim, buf.episode_states.get(int(buf.episode[i])), size)
        for i, sim in zip(rows, buf.sim_states[rows], strict=True)
    ]
    with torch.no_grad():
        image = clip.get_image_features(**processor(images=frames, return_tensors="pt"))
        text = clip.get_text_features(
            **processor(text=[trainer.spec.description], return_tensors="pt", padding=True, truncation=True)
        )
    image, text = (getattr(x, "pooler_output", x) for x in (image, text))  # transformers 5 wraps them
    cosine = torch.nn.functional.cosine_similarity(image, text, dim=-1).numpy()
    assert np.allclose(rewards[rows].numpy(), cosine, atol=1e-5) and np.ptp(cosine) > 0
