"""Offline teachers (simulated VLM, scripted) and CoRe's video-level labeler over the fake server."""

import numpy as np
import pytest

from corerl.analysis.labels import label_stats
from corerl.config import ProviderConfig, TeacherConfig
from corerl.feedback.client import ChatClient
from corerl.feedback.teachers import ScriptedTeacher, SimulatedVLM, VideoVLMTeacher, true_label
from corerl.interface import BufferView
from corerl.rollouts import collect
from corerl.segments import UniformSampler, valid_starts
from corerl.tasks import make_task
from corerl.types import Preference, Segment, SegmentPair, importance_weights
from tests.fake_openai import FakeOpenAI


def seg(progress, reward=None):
    progress = np.asarray(progress, dtype=np.float64)
    n = len(progress)
    reward = progress if reward is None else np.asarray(reward, dtype=np.float64)
    return Segment(0, 0, np.zeros((n, 39), np.float32), np.zeros((n, 4), np.float32), progress, reward)


def synthetic_pairs(n, rng, length=20):
    pairs = []
    for i in range(n):
        a, b = rng.uniform(0, 1, 2) * (rng.uniform() < 0.8)  # 20 % of pairs both at progress 0 (ties)
        pairs.append(SegmentPair(seg(np.linspace(a, a + 0.05, length)), seg(np.linspace(b, b + 0.05, length)), str(i)))
    return pairs


def test_importance_weights_interpolate_then_softmax():
    w = importance_weights([0.0, 0.5, 1.0], 5)
    dense = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    assert w == pytest.approx(np.exp(dense) / np.exp(dense).sum())
    assert importance_weights([0.3], 4) == pytest.approx(np.full(4, 0.25))


def test_preference_rejects_bad_labels():
    with pytest.raises(ValueError):
        Preference(0.7, None, None, "x")
    with pytest.raises(ValueError):
        Preference(1.0, np.array([0.5, 0.6]), None, "x")


@pytest.mark.parametrize("rates", [(0.515, 0.150), (0.416, 0.156)], ids=["video", "image"])
def test_simulated_vlm_reproduces_configured_rates(rates):
    correct, incorrect = rates
    config = TeacherConfig(correct=correct, incorrect=incorrect)
    teacher = SimulatedVLM(config, seed=0)
    pairs = synthetic_pairs(3000, np.random.default_rng(0))
    labels = []
    for k in range(0, len(pairs), 20):
        labels += teacher.label(pairs[k : k + 20])
    stats = label_stats(pairs, labels)
    assert stats["correct_pct"] == pytest.approx(100 * correct, abs=2.5)
    assert stats["incorrect_pct"] == pytest.approx(100 * incorrect, abs=2.5)
    assert stats["score_spearman"] == pytest.approx(0.48, abs=0.04)
    # errors concentrate on near-ties: the closest quarter of answered pairs is wrong far more often than the rest
    answered = [
        (abs(p.second.progress.mean() - p.first.progress.mean()), lab.y != true_label(p))
        for p, lab in zip(pairs, labels, strict=True)
        if lab.comparable and true_label(p) != 0.5
    ]
    answered.sort()
    quarter = len(answered) // 4
    close_err = np.mean([w for _, w in answered[:quarter]])
    far_err = np.mean([w for _, w in answered[-quarter:]])
    assert close_err > 2 * far_err
    assert all(lab.source == "simulated-vlm-video" and lab.w0.sum() == pytest.approx(1) for lab in labels)


def test_scripted_teacher_rules():
    pairs = [
        SegmentPair(seg([0.1] * 4, [1, 1, 1, 1]), seg([0.1] * 4, [2, 2, 2, 2]), "a"),
        SegmentPair(seg([0.1] * 4, [3, 3, 3, 3]), seg([0.1] * 4, [1, 1, 1, 1]), "b"),
        SegmentPair(seg([0.1] * 4, [1, 1, 1, 1]), seg([0.1] * 4, [1, 1, 1, 1.01]), "c"),
    ]
    oracle = ScriptedTeacher(TeacherConfig(teacher="scripted"), 0).label(pairs)
    assert [p.y for p in oracle] == [1.0, 0.0, 1.0]
    equal = ScriptedTeacher(TeacherConfig(teacher="scripted", eps_equal=0.1), 0).label(pairs)
    assert [p.y for p in equal] == [1.0, 0.0, 0.5]  # margin = mean return 6.5/... ; thresholds scaled once
    # margin 6.5 (mean segment return): skip drops pairs whose best return < 0.7 * 6.5 = 4.55
    skip = ScriptedTeacher(TeacherConfig(teacher="scripted", eps_skip=0.7), 0).label(pairs)
    assert [p is None for p in skip] == [False, False, True]
    # myopic gamma weights late steps: [4,0,0,0] vs [0,0,0,3] flips under gamma = 0.5
    late = [SegmentPair(seg([0.1] * 4, [4, 0, 0, 0]), seg([0.1] * 4, [0, 0, 0, 3]), "m")]
    assert ScriptedTeacher(TeacherConfig(teacher="scripted"), 0).label(late)[0].y == 0.0
    assert ScriptedTeacher(TeacherConfig(teacher="scripted", gamma=0.5), 0).label(late)[0].y == 1.0
    flipped = ScriptedTeacher(TeacherConfig(teacher="scripted", eps_mistake=1.0), 0).label(pairs)
    assert [p.y for p in flipped] == [0.0, 1.0, 0.0]


def test_uniform_sampler_stays_inside_episodes():
    buffer = collect("metaworld/drawer-open", 3, seed=0, episode_length=40)
    starts = valid_starts(BufferView(buffer), 20)
    assert len(starts) == 3 * 21
    pairs = UniformSampler(20, np.random.default_rng(0)).sample(BufferView(buffer), 30)
    for pair in pairs:
        for s in (pair.first, pair.second):
            assert len(s) == 20 and (buffer.episode[s.start : s.start + 20] == s.episode).all()
    assert len({p.query_id for p in pairs}) == 30


LABEL = (
    "#decision#: B\n#evaluate task completion for each frame in the video clip#:\n"
    "A: [0.1, 0.2, 0.2]\nB: [0.3, 0.6, 0.9]"
)


@pytest.fixture(scope="module")
def vlm_setup():
    buffer = collect("metaworld/sweep-into", 1, seed=0, sim_states=True, episode_length=60)
    pairs = UniformSampler(20, np.random.default_rng(0)).sample(BufferView(buffer), 3)
    task = make_task("metaworld/sweep-into", 0)
    image = np.zeros((300, 300, 3), np.uint8)
    return pairs, task, image


def vlm_teacher(server, tmp_path, task, image, **overrides):
    config = ProviderConfig(
        provider="vllm",
        base_url=server.url,
        model="fake-vlm",
        backoff_s=0.01,
        max_retries=1,
        check_images=False,
        **overrides,
    )
    client = ChatClient(config, tmp_path / "cache.sqlite", tmp_path / "audit.jsonl")
    return VideoVLMTeacher(client, task, image, image, 3, tmp_path / "labels.jsonl")


def test_video_labeler_two_stages_and_replay(vlm_setup, tmp_path):
    pairs, task, image = vlm_setup
    server = FakeOpenAI()
    try:

        def responder(body):
            content = body["messages"][0]["content"]
            if isinstance(content, list):  # stage 1 carries the images
                assert sum(p["type"] == "image_url" for p in content) == 8  # start, goal, 3 + 3 frames
                labels = [p["text"] for p in content if p["type"] == "text"]
                assert "Video clip A, frame 1:" in labels and "Video clip B, frame 3:" in labels
                return "analysis: clip B moves the cube towards the hole"
            assert "analysis: clip B moves" in content
            return LABEL

        server.responder = responder
        teacher = vlm_teacher(server, tmp_path, task, image)
        labels = teacher.label(pairs)
        assert [p.y for p in labels] == [1.0, 1.0, 1.0]
        assert labels[0].w1 == pytest.approx(importance_weights([0.3, 0.6, 0.9], 20))
        assert labels[0].source == "vlm:fake-vlm"
        requests = len(server.requests)
        assert requests == 6
        replay = vlm_teacher(server, tmp_path, task, image, cache="replay").label(pairs)
        assert len(server.requests) == requests  # zero new requests
        for a, b in zip(labels, replay, strict=True):
            assert a.y == b.y and np.array_equal(a.w0, b.w0) and np.array_equal(a.w1, b.w1)
    finally:
        server.close()


def test_video_labeler_never_turns_failures_into_labels(vlm_setup, tmp_path):
    pairs, task, image = vlm_setup
    server = FakeOpenAI()
    try:
        # pair 0: stage 1 fails for good (400); pair 1: unreadable label; pair 2: fine
        server.responder = lambda body: "analysis" if isinstance(body["messages"][0]["content"], list) else LABEL
        teacher = vlm_teacher(server, tmp_path, task, image, concurrency=1, cache="off")
        server.script.extend(
            [
                ("status", 400, {}, None),
                ("reply", "analysis"),
                ("reply", "analysis"),
                ("reply", "I refuse to answer."),
                ("reply", LABEL),
            ]
        )
        labels = teacher.label(pairs)
        assert labels[0] is None and labels[1] is None and labels[2].y == 1.0
        assert teacher.failures == {"request": 1, "parse": 1}
        log = (tmp_path / "labels.jsonl").read_text()
        assert "request: " in log and "parse: " in log
    finally:
        server.close()
