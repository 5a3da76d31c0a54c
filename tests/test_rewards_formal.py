"""FRM: F_p by hand, the search keeps the best by id and logs every candidate, offline proposer output."""

import json

import numpy as np
import pytest

from corerl.errors import RewardProgramError
from corerl.rewards.formal import FormalRewardSearch, fp_scorer, preference_accuracy
from corerl.rewards.program import compile_reward_program
from corerl.rewards.proposers import LLMProposer, OfflineProposer, PolicyFeedback
from corerl.tasks import task_spec
from corerl.types import Preference, Segment, SegmentPair


def test_fp_by_hand():
    r0 = np.array([1.0, 2.0, 3.0, 1.0, 5.0])
    r1 = np.array([2.0, 1.0, 3.0, 4.0, 1.0])
    y = np.array([1.0, 1.0, 1.0, 0.5, 0.0])
    # pair 0: r1 > r0, y=1 -> 1 ; pair 1: r0 > r1, y=1 -> 0 ; pair 2: tie -> 0 ; pair 3: y=.5 -> .5 ; pair 4: -> 1
    assert preference_accuracy(r0, r1, y) == pytest.approx((1 + 0 + 0 + 0.5 + 1) / 5)


def seg(obs_value: float, length: int = 4) -> Segment:
    obs = np.zeros((length, 39), np.float32)
    obs[:, 4] = obs_value  # object x
    return Segment(0, 0, obs, np.zeros((length, 4), np.float32), np.zeros(length), np.zeros(length))


def test_fp_scorer_sums_steps_per_segment():
    spec = task_spec("metaworld/sweep-into")
    program = compile_reward_program(
        "def reward_function(observation, action, target_pos):\n    x = observation[4] * 0.1\n    return x, {'x': x}\n"
    )
    items = [
        (SegmentPair(seg(1.0), seg(2.0), "a"), Preference(1.0, None, None, "t")),
        (SegmentPair(seg(3.0), seg(2.0), "b"), Preference(1.0, None, None, "t")),
        (SegmentPair(seg(3.0), seg(2.0), "c"), Preference(0.5, None, None, "t")),
    ]
    assert fp_scorer(spec, items)(program) == pytest.approx((1 + 0 + 0.5) / 3)
    assert fp_scorer(spec, items, "code")(program) == pytest.approx(1 / 2)  # the strict labels only


def test_fp_rules_differ_on_ties_and_no_preference_as_the_paper_and_the_code_count_them():
    r0, r1 = np.array([1.0, 2.0, 2.0, 2.0]), np.array([1.0, 1.0, 1.0, 3.0])  # a tie, two 0-wins, a 1-win
    y = np.array([0.0, 0.0, 0.5, 1.0])
    # paper: the tie earns 0, a correct strict pair 1, the no-preference pair 0.5 for its strict order
    assert preference_accuracy(r0, r1, y) == pytest.approx((0 + 1 + 0.5 + 1) / 4)
    # code: over the 3 strict labels; the tie reads as "sigma^0 preferred" (not r0 < r1), here correct
    assert preference_accuracy(r0, r1, y, "code") == pytest.approx(3 / 3)
    assert np.isnan(preference_accuracy(r0[2:3], r1[2:3], y[2:3], "code"))  # no strict label


def test_offline_proposer_is_deterministic_and_valid():
    spec = task_spec("metaworld/hammer")
    a = OfflineProposer(seed=3).propose(spec, None, None, 4)
    b = OfflineProposer(seed=3).propose(spec, None, None, 4)
    assert a == b and len(set(a)) == 4
    for source in a:
        program = compile_reward_program(source)
        obs = np.random.default_rng(0).normal(0, 0.2, (50, 39))
        total, components = program(obs, np.zeros((50, 4)), obs[:, 36:39])
        assert np.all(np.abs(total) <= 1) and components
        program.close()


def test_offline_programs_stay_within_the_formal_clip():
    # Where hand, objects and target coincide and the gripper is open every term is at its maximum, its weight.
    spec = task_spec("metaworld/drawer-open")
    obs = np.zeros((1, 39))
    obs[:, 3] = 1.0
    highest = {}
    for max_reward in (0.5, 1.0):
        proposer = OfflineProposer(seed=5, max_reward=max_reward)
        sources = proposer.propose(spec, None, None, 4)
        sources += proposer.propose(spec, sources[0], PolicyFeedback(10, {}, 0.0), 4)
        tops = []
        for source in sources:
            program = compile_reward_program(source)
            tops.append(float(program(obs, np.zeros((1, 4)), np.zeros((1, 3)))[0][0]))
            program.close()
        highest[max_reward] = max(tops)
    assert highest[0.5] <= 0.5 + 1e-3 < highest[1.0]  # above the clip a program's signal is lost
    with pytest.raises(ValueError, match="max_reward"):
        OfflineProposer(0, max_reward=0.0)


class FixedProposer:
    name = "fixed"

    def __init__(self, rounds):
        self.rounds = list(rounds)
        self.seen = []

    def propose(self, task, best, feedback, k):
        self.seen.append((best, feedback))
        return self.rounds.pop(0)


def const(value: float) -> str:
    return f"```python\ndef reward_function(observation, action, target_pos):\n    return {value}, {{}}\n```"


def test_search_keeps_best_by_id_logs_candidates_and_feeds_back_failures(tmp_path):
    spec = task_spec("metaworld/sweep-into")
    proposer = FixedProposer(
        [[const(0.1), const(0.3), "no code here"], [const(0.2), const(0.0).replace("def ", "import os\ndef ")]]
    )
    search = FormalRewardSearch(spec, proposer, 3, tmp_path)
    scores = {"0.1": 0.2, "0.3": 0.9, "0.2": 0.5}

    def score(program):
        return scores[program.source.split("return ")[1].split(",")[0]]

    best = search.search(score)
    assert best.fp == 0.9 and "0.3" in best.source
    failures = search.failures()
    assert len(failures) == 1 and "no python code block" in failures[0]
    best2 = search.search(score, PolicyFeedback(failures=failures))
    assert best2.id == best.id  # the incumbent (0.9) beats the new 0.5
    assert proposer.seen[1][0] == best.source
    lines = [json.loads(x) for x in (tmp_path / "search.jsonl").read_text().splitlines()]
    candidates = [x for x in lines if "status" in x]
    assert len(candidates) == 5 and sum(x["status"] == "rejected" for x in candidates) == 2
    assert all((tmp_path / x["file"]).exists() for x in candidates)
    assert (tmp_path / "best.py").read_text() == best.source
    state = search.state_dict()
    again = FormalRewardSearch(spec, proposer, 3)
    again.load_state_dict(state)
    assert again.best.id == best.id and again.best_program(np.zeros((2, 39)), np.zeros((2, 4)), np.zeros((2, 3)))[
        0
    ] == pytest.approx([0.3, 0.3])


def test_llm_prompt_carries_reward_info_feedback_and_failures():
    spec = task_spec("metaworld/drawer-open")
    proposer = LLMProposer(client=None)
    first = proposer.messages(spec, None, None)
    assert [m["role"] for m in first] == ["system", "user"]
    assert "reward_function(observation, action, target_pos)" in first[0]["content"]
    assert "hand_pos = observation[0:3]" in first[1]["content"] and spec.description in first[1]["content"]
    feedback = PolicyFeedback(10, {"reach": (0.5, 0.2, 0.0)}, 0.1, ["candidate abc: syntax error line 2"])
    later = proposer.messages(spec, "def reward_function(observation, action, target_pos):\n    return 0, {}", feedback)
    text = later[2]["content"]
    assert "reach: max 0.5000, mean 0.2000, min 0.0000" in text and "task_score: 0.1000" in text
    assert "candidate abc: syntax error line 2" in text


class FailingProposer:
    name = "failing"

    def propose(self, task, best, feedback, k):
        from corerl.errors import ProviderError

        raise ProviderError("fake-model: gave up after 7 attempts; last: HTTP 503")


def test_a_failed_proposer_keeps_the_previous_best_and_reports_why(tmp_path):
    spec = task_spec("metaworld/sweep-into")
    search = FormalRewardSearch(spec, FixedProposer([[const(0.3)]]), 1, tmp_path)
    first = search.search(lambda program: 0.5)
    search.proposer = FailingProposer()
    again = search.search(lambda program: 0.5)
    assert again.id == first.id
    assert "proposer failed" in search.failures()[0] and "HTTP 503" in search.failures()[0]


def test_llm_proposer_falls_back_to_single_calls_when_n_is_rejected(tmp_path):
    from corerl.config import ProviderConfig
    from corerl.feedback.client import ChatClient
    from tests.fake_openai import FakeOpenAI

    server = FakeOpenAI(lambda body: const(0.1))
    try:
        server.script.append(("status", 400, {}, {"error": {"message": "n > 1 is not supported"}}))
        config = ProviderConfig(provider="vllm", base_url=server.url, model="m", backoff_s=0.01, cache="off")
        proposer = LLMProposer(ChatClient(config, tmp_path / "c.sqlite"))
        answers = proposer.propose(task_spec("metaworld/hammer"), None, None, 3)
        assert len(answers) == 3 and all("reward_function" in a for a in answers)
        assert server.requests[0]["n"] == 3 and [r["n"] for r in server.requests[1:]] == [1, 1, 1]
        assert all(r["temperature"] >= 0.7 for r in server.requests)
    finally:
        server.close()


def test_llm_proposer_on_a_server_refusing_everything_sends_two_requests_not_k_more(tmp_path):
    from corerl.config import ProviderConfig
    from corerl.errors import ProviderError
    from corerl.feedback.client import ChatClient
    from tests.fake_openai import FakeOpenAI

    server = FakeOpenAI(lambda body: const(0.1))
    try:
        for _ in range(6):
            server.script.append(("status", 400, {}, {"error": {"message": "bad request"}}))
        config = ProviderConfig(provider="vllm", base_url=server.url, model="m", backoff_s=0.01, cache="off")
        proposer = LLMProposer(ChatClient(config, tmp_path / "c.sqlite"))
        with pytest.raises(ProviderError):
            proposer.propose(task_spec("metaworld/hammer"), None, None, 4)
        assert [r["n"] for r in server.requests] == [4, 1]
    finally:
        server.close()


def test_offline_proposer_never_writes_two_components_of_one_name():
    from corerl.rewards.program import compile_reward_program
    from corerl.rewards.proposers import OfflineProposer, PolicyFeedback
    from corerl.tasks import task_spec

    spec = task_spec("metaworld/sweep-into")
    proposer = OfflineProposer(0)
    best = proposer.propose(spec, None, None, 1)[0]
    feedback = PolicyFeedback(10, {}, 0.0)
    for _ in range(60):  # many mutation rounds: "full" turns an axis component into one that may already exist
        sources = proposer.propose(spec, best, feedback, 4)
        for source in sources:
            names = [line.split(" = ")[0].strip() for line in source.splitlines() if "_weight = " in line]
            assert len(names) == len(set(names))
        best = sources[0]
    program = compile_reward_program(best)
    program.close()


def _formal_source_over(program, first_x=0.0, n=6):
    import types

    import torch

    from corerl.interface import BufferView
    from corerl.modules.formal import program_source
    from corerl.rl.buffer import ReplayBuffer

    rng = np.random.default_rng(0)
    obs = rng.normal(0, 0.3, (n, 39))
    obs[0, 0] = first_x
    buffer = ReplayBuffer(n, 39, 4, ("env_dense",), torch.device("cpu"), torch.Generator())
    for row in obs:
        buffer.add(row, rng.uniform(-1, 1, 4), row, False, {"env_dense": 0.0}, 0)
    ctx = types.SimpleNamespace(buffer=BufferView(buffer), spec=task_spec("metaworld/drawer-open"))
    return program_source(ctx, [program], clip=0.5), np.arange(n)


def test_formal_reward_survives_one_dead_worker(caplog):
    program = compile_reward_program(
        "def reward_function(observation, action, target_pos):\n    return 0.75, {'a': 0.75}\n"
    )
    source, idx = _formal_source_over(program)
    assert source(idx) == pytest.approx([0.5] * 6)  # clipped at the formal clip
    worker = program._worker

    def dies_mid_call(header, payload, *args):  # as under the kernel's OOM killer: the process ends during the call
        worker.proc.kill()
        return type(worker).call(worker, header, payload, *args)

    worker.call = dies_mid_call
    with caplog.at_level("WARNING", logger="corerl.modules.formal"):
        assert source(idx) == pytest.approx([0.5] * 6)
    assert "retrying once" in caplog.text and "killed its worker" in caplog.text
    program.close()


def test_formal_reward_that_fails_twice_ends_the_run(caplog):
    program = compile_reward_program(
        "def reward_function(observation, action, target_pos):\n"
        "    if observation[0] > 100:\n        return observation[1000], {}\n    return 0.1, {'a': 0.1}\n"
    )
    source, idx = _formal_source_over(program, first_x=1000.0)
    with (
        caplog.at_level("WARNING", logger="corerl.modules.formal"),
        pytest.raises(RewardProgramError, match="index 1000"),
    ):
        source(idx)
    assert caplog.text.count("retrying once") == 1
    program.close()


@pytest.mark.parametrize("value", [3.0, -3.0])
def test_formal_reward_clips_a_program_outside_the_clip_instead_of_rejecting_it(value):
    program = compile_reward_program(
        f"def reward_function(observation, action, target_pos):\n    return {value}, {{'a': {value}}}\n"
    )
    source, idx = _formal_source_over(program)
    np.testing.assert_array_equal(source(idx), [np.sign(value) * 0.5] * 6)  # exactly +-clip
    program.close()


@pytest.mark.parametrize("style", ["core", "eureka", "text2reward"])
def test_llm_prompts_state_the_clip_that_is_used(style):
    spec = task_spec("metaworld/drawer-open")
    best = "def reward_function(observation, action, target_pos):\n    return 0, {}"
    feedback = PolicyFeedback(10, {"reach": (0.5, 0.2, 0.0)}, 0.1)
    for clip, stated in ((0.5, "[-0.5, 0.5]"), (1.0, "[-1, 1]")):
        first = LLMProposer(client=None, style=style, clip=clip).messages(spec, None, None)
        assert stated in first[0]["content"]  # the system prompt
        assert "larger values are clipped to this range" in first[0]["content"]
        assert "return reward, {}" in first[0]["content"]  # its literal braces survive .format
        later = LLMProposer(client=None, style=style, clip=clip).messages(spec, best, feedback)
        if style != "text2reward":
            assert stated in later[2]["content"]  # the feedback prompt restates it
        if clip == 0.5:
            # the only "[-1, 1]" left is the action range of the task's reward info, not a reward range
            text = "\n".join(m["content"] for m in later).replace("The action range is [-1, 1].", "")
            text = text.replace("-d action in [-1, 1]", "")  # Eureka's description of the action
            assert "[-1, 1]" not in text and "{clip}" not in text
    with pytest.raises(ValueError, match="clip"):
        LLMProposer(client=None, clip=0.0)


def test_a_program_returning_3_trains_with_a_clipped_formal_reward_instead_of_ending_the_run(tmp_path):
    from corerl.config import apply_overrides, preset
    from corerl.trainer import Trainer
    from tests.fake_openai import FakeOpenAI

    server = FakeOpenAI(lambda body: const(3.0).replace("{}", "{'a': 3.0}"))
    try:
        provider = {"provider": "vllm", "base_url": server.url, "model": "m", "backoff_s": 0.01}
        config = apply_overrides(
            preset("smoke"),
            {"task": "metaworld/drawer-open", "method": "frm", "steps": 500,
             "frm": {"proposer": "llm", "provider": provider, "candidate_fraction": 0.0, "candidate_steps": 0}},
        )  # fmt: skip
        trainer = Trainer(config, tmp_path / "r")
        summary = trainer.run()
    finally:
        server.close()
    assert "[-1, 1]" in server.requests[0]["messages"][0]["content"]  # the prompt states frm.clip, the paper's
    assert summary["formal_searches"] == 2 and summary["formal_best"] is not None
    rows = [json.loads(x) for x in (tmp_path / "r" / "formal" / "search.jsonl").read_text().splitlines()]
    assert all(r["status"] == "ok" for r in rows if "status" in r)  # never rejected for its range
    column = trainer.buffer.rewards[: trainer.buffer.size, trainer.buffer.reward_index("formal")]
    assert trainer.buffer.size == 500 and column.min() == column.max() == 1.0
    metrics = (tmp_path / "r" / "metrics.csv").read_text().splitlines()
    header, last = metrics[0].split(","), metrics[-1].split(",")
    episode_steps = 500  # one MetaWorld episode: its formal return is 1.0 per step
    assert float(last[header.index("formal_return")]) == pytest.approx(1.0 * episode_steps)


@pytest.mark.parametrize(
    ("successes", "frm", "chosen", "steps"),
    [
        ({1: 0.0, 2: 0.6, 3: 0.6}, {"candidate_steps": 200}, 2, 200),  # the highest; a tie: the first proposed
        ({1: 0.2, 2: 0.0, 3: 0.8}, {"candidate_steps": 0}, 3, 1000),  # a tenth of the run's 10,000 steps
        ({1: 0.0, 2: 0.0, 3: 0.0}, {"candidate_steps": 0, "candidate_fraction": 0.05}, 1, 500),  # the first
    ],
)
def test_fc_chooses_by_candidate_success_alone_with_its_steps_per_candidate(
    successes, frm, chosen, steps, tmp_path, monkeypatch
):
    from corerl.config import apply_overrides, preset
    from corerl.interface import CandidateRun
    from corerl.trainer import Trainer

    trained = []

    def train_candidate(self, build, component, n_steps, eval_episodes, index, folder, shared_seed=False):
        trained.append((index, n_steps, folder.name))
        return CandidateRun(folder, 1.0 - successes[index], successes[index], None, None, None)  # train scores

    monkeypatch.setattr(Trainer, "train_candidate", train_candidate)
    config = apply_overrides(
        preset("smoke"),
        {"task": "metaworld/drawer-open", "method": "frm", "steps": 10_000, "frm": {"candidates": 3, **frm}},
    )
    trainer = Trainer(config, tmp_path / "r")
    trainer.run(until=1)
    formal = trainer.modules["formal"]
    assert [(i, n) for i, n, _ in trained] == [(1, steps), (2, steps), (3, steps)]
    by_index = {i: name.split("_", 1)[1] for i, _, name in trained}  # candidate number -> program id
    assert formal.fc_scores == {by_index[i]: s for i, s in successes.items()}
    assert formal.search.best_program.id == by_index[chosen]
    assert formal.summary()["fc_env_steps"] == 3 * steps


def test_fc_by_evaluation_success_is_the_option(tmp_path, monkeypatch):
    from corerl.config import apply_overrides, preset
    from corerl.interface import CandidateRun
    from corerl.trainer import Trainer

    evaluation, training = {1: 0.1, 2: 0.9}, {1: 0.7, 2: 0.2}
    monkeypatch.setattr(
        Trainer,
        "train_candidate",
        lambda self, build, c, n, e, index, folder, shared_seed=False: CandidateRun(
            folder, evaluation[index], training[index], None, None, None
        ),
    )
    chosen = {}
    for score in ("train", "eval"):
        config = apply_overrides(
            preset("smoke"),
            {"task": "metaworld/drawer-open", "method": "frm", "steps": 100, "frm": {"candidate_score": score}},
        )
        trainer = Trainer(config, tmp_path / score)
        trainer.run(until=1)
        formal = trainer.modules["formal"]
        chosen[score] = formal.fc_index[formal.search.best.id]
    assert chosen == {"train": 1, "eval": 2}


@pytest.mark.parametrize("seeds, expected", [("own", [7001, 7002]), ("shared", [7000, 7000])])
def test_fc_candidates_train_on_their_own_seeds_or_one_shared_seed(seeds, expected, tmp_path, monkeypatch):
    """Real short trainings: each candidate's child run records its seed, and shared ones see the same random
    phase (the same observations and actions before the first update), own ones do not."""
    from corerl.config import apply_overrides, preset
    from corerl.trainer import Trainer

    random_phases = []
    train = Trainer.train_candidate

    def recording(self, *args, **kwargs):
        run = train(self, *args, **kwargs)
        idx = np.arange(100)  # the child's random_steps: min(run's, candidate steps // 2)
        random_phases.append((run.buffer.obs(idx).numpy(), run.buffer.action(idx).numpy()))
        return run

    monkeypatch.setattr(Trainer, "train_candidate", recording)
    config = apply_overrides(
        preset("smoke"),
        {
            "task": "metaworld/button-press",
            "method": "frm",
            "seed": 7,
            "steps": 10_000,
            "random_steps": 1_000,
            "frm": {"candidates": 2, "candidate_steps": 200, "candidate_seeds": seeds},
        },
    )
    Trainer(config, tmp_path / "r").run(until=1)
    folders = sorted((tmp_path / "r" / "formal" / "fc").iterdir())
    assert [json.loads((f / "config.json").read_text())["seed"] for f in folders] == expected
    (obs_a, act_a), (obs_b, act_b) = random_phases
    same = np.array_equal(obs_a, obs_b) and np.array_equal(act_a, act_b)
    assert same == (seeds == "shared")
