"""CoRe with a "real" VLM teacher and LLM proposer: the fake OpenAI-compatible server on loopback plays both."""

import json

import pytest

from corerl.config import apply_overrides, preset
from corerl.preferences import PreferenceStore
from corerl.trainer import Trainer
from tests.fake_openai import FakeOpenAI

CODE = """Analysis: the hand must reach the handle, then pull it.

```python
import numpy as np
def reward_function(observation, action, target_pos):
    hand_pos = observation[0:3]
    handle_pos = observation[4:7]
    reach_temperature = 0.1
    open_temperature = 0.2
    reach = 0.4 * np.exp(-np.linalg.norm(hand_pos - handle_pos) / reach_temperature)
    opened = 0.6 * np.exp(-np.linalg.norm(handle_pos - target_pos) / open_temperature)
    total = reach + opened
    return total, {"reach": reach, "open": opened}
```"""

LABEL = (
    "#decision#: A\n#evaluate task completion for each frame in the video clip#:\n"
    "A: [0.2, 0.4, 0.6]\nB: [0.1, 0.1, 0.1]"
)


def responder(body):
    messages = body["messages"]
    if messages[0]["role"] == "system":
        return CODE  # formal-reward prompts
    content = messages[0]["content"]
    if isinstance(content, list):
        images = sum(p["type"] == "image_url" for p in content)
        return "Red" if images == 1 else "Clip A moves the drawer, clip B does not."
    return LABEL


@pytest.fixture
def server():
    fake = FakeOpenAI(responder)
    yield fake
    fake.close()


def provider(server, **extra):
    return {
        "provider": "vllm",
        "base_url": server.url,
        "model": "fake-model",
        "backoff_s": 0.01,
        "price_input_per_mtok": 1.0,
        "price_output_per_mtok": 2.0,
        **extra,
    }


def test_core_with_vlm_teacher_and_llm_proposer(server, tmp_path, monkeypatch):
    secret = "sk-e2e-secret-4242"
    monkeypatch.setenv("FAKE_VLM_KEY", secret)
    config = apply_overrides(
        preset("smoke"),
        {
            "task": "metaworld/drawer-open",
            "method": "core",
            "steps": 1000,
            "teacher": {"teacher": "vlm", "provider": provider(server, api_key_env="FAKE_VLM_KEY")},
            "frm": {"proposer": "llm", "provider": provider(server, api_key_env="FAKE_VLM_KEY")},
        },
    )
    summary = Trainer(config, tmp_path / "run").run()
    assert summary["teacher"] == "vlm:fake-model" and summary["offline_stand_ins"] == []
    # the key reaches the server on every request and no byte of the run folder
    sent = [{k.lower(): v for k, v in h.items()}.get("authorization") for h in server.headers]
    assert len(sent) == len(server.requests) > 10 and set(sent) == {f"Bearer {secret}"}
    files = [f for f in (tmp_path / "run").rglob("*") if f.is_file()]
    assert len(files) > 10 and not [f for f in files if secret.encode() in f.read_bytes()]
    stage1 = [
        r
        for r in server.requests
        if isinstance(r["messages"][0]["content"], list)
        and sum(p["type"] == "image_url" for p in r["messages"][0]["content"]) == 8
    ]
    # identical clips (the hidden robot moved nothing) are answered from the cache: images count what was sent
    assert summary["labels"] == 12 and 1 <= len(stage1) <= 12
    assert summary["images_sent"] == 1 + 8 * len(stage1)
    assert summary["tokens"] > 0 and summary["cost_usd"] > 0
    assert summary["vlm_requests"] + summary["vlm_cache_hits"] == 1 + 2 * 12  # image check + two stages per pair
    assert summary["formal_searches"] == 3 and summary["llm_model"] == "fake-model"
    labels = PreferenceStore(tmp_path / "run" / "preferences.sqlite").items()
    assert all(pref.y == 0.0 and pref.source == "vlm:fake-model" for _, pref in labels)
    records = [json.loads(x) for x in (tmp_path / "run" / "queries" / "labels.jsonl").read_text().splitlines()]
    assert len(records) == 12 and all(r["decision"] == "A" for r in records)
    assert (tmp_path / "run" / "formal" / "best.py").read_text().count("reward_function") == 1


def test_replay_mode_reruns_a_core_run_without_requests(server, tmp_path):
    def config(cache):
        return apply_overrides(
            preset("smoke"),
            {
                "task": "metaworld/drawer-open",
                "method": "core",
                "steps": 500,
                "teacher": {
                    "teacher": "vlm",
                    "provider": provider(server, cache=cache, cache_path=str(tmp_path / "cache.sqlite")),
                },
            },
        )

    first = Trainer(config("use"), tmp_path / "a").run()
    sent = len(server.requests)
    again = Trainer(config("replay"), tmp_path / "b").run()
    assert len(server.requests) == sent  # every answer came from the cache
    a = [(p.first.start, lab.y) for p, lab in PreferenceStore(tmp_path / "a" / "preferences.sqlite").items()]
    b = [(p.first.start, lab.y) for p, lab in PreferenceStore(tmp_path / "b" / "preferences.sqlite").items()]
    assert a == b and first["labels"] == again["labels"] and again["vlm_cost_usd"] == 0
