"""Offline teachers (simulated VLM, scripted) and CoRe's video-level labeler over the fake server."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from corerl.analysis.labels import label_stats
from corerl.config import ProviderConfig, TeacherConfig
from corerl.feedback.client import ChatClient
from corerl.feedback.teachers import ScriptedTeacher, SimulatedVLM, VideoVLMTeacher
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


def test_importance_weights_interpolate_then_softmax():
    w = importance_weights([0.0, 0.5, 1.0], 5)
    dense = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    assert w == pytest.approx(np.exp(dense) / np.exp(dense).sum())
    assert importance_weights([0.3], 4) == pytest.approx(np.full(4, 0.25))


def test_importance_weights_put_each_score_on_the_step_that_was_shown():
    # a 20-step clip shows steps 0, 10 and 19 (linspace 0, 9.5, 19 rounded): score 0.5 belongs to step 10 exactly
    w = importance_weights([0.0, 0.5, 1.0], 20)
    dense = np.concatenate([np.arange(11) * 0.05, 0.5 + np.arange(1, 10) * (0.5 / 9)])
    assert w == pytest.approx(np.exp(dense) / np.exp(dense).sum(), rel=1e-12)


def test_preference_rejects_bad_labels():
    with pytest.raises(ValueError):
        Preference(0.7, None, None, "x")
    with pytest.raises(ValueError):
        Preference(1.0, np.array([0.5, 0.6]), None, "x")


def _sweep_segment(cube_y, hand_x=0.0, length=20, reward=None):
    """A sweep-into segment: the cube moves along y from cube_y[0] to cube_y[1] towards the hole at y = 0.84."""
    obs = np.zeros((length, 39), np.float32)
    obs[:, 0] = hand_x  # the hidden hand
    obs[:, 1] = np.linspace(0.5, 0.7, length)
    obs[:, 4:7] = np.stack([np.zeros(length), np.linspace(*cube_y, length), np.full(length, 0.02)], 1)
    obs[:, 36:39] = [0.0, 0.84, 0.02]
    env = np.zeros(length) if reward is None else reward
    return Segment(0, 0, obs, np.zeros((length, 4), np.float32), None, env)


def _sweep_teacher(seed=0, **changes):
    return SimulatedVLM(TeacherConfig(**changes), seed, "metaworld/sweep-into")


def test_simulated_vlm_sees_no_hidden_arm_and_answers_identical_frames_with_no_preference():
    teacher = _sweep_teacher()
    rng = np.random.default_rng(0)
    pairs = []
    for i in range(200):
        y0, y1 = sorted(rng.uniform(0.55, 0.8, 2))
        first = _sweep_segment((y0, y1), hand_x=0.0)
        second = _sweep_segment((y0, y1), hand_x=rng.uniform(-0.3, 0.3))  # only the invisible arm differs
        second.obs[:, 1:3] += rng.uniform(-0.2, 0.2, 2).astype(np.float32)
        pairs.append(SegmentPair(first, second, str(i)))
    labels = teacher.label(pairs)
    assert all(lab.y == 0.5 for lab in labels)  # identical shown frames: never a preference
    assert all(lab.scores[0] == lab.scores[1] for lab in labels)


def test_simulated_vlm_reads_only_the_shown_frames():
    teacher = _sweep_teacher()
    first, second = _sweep_segment((0.6, 0.62)), _sweep_segment((0.6, 0.80))
    base = teacher.label([SegmentPair(first, second, "a")])[0]
    assert base.y == 1.0  # the cube of clip B ends much closer to the hole
    for k in (1, 5, 12, 18):  # frames 0, 10 and 19 are shown (3 per clip)
        changed = _sweep_segment((0.6, 0.80))
        changed.obs[k, 4:7] = [0.3, 0.5, 0.02]
        again = teacher.label([SegmentPair(first, changed, "a")])[0]
        assert (again.y, again.scores) == (base.y, base.scores)
    changed = _sweep_segment((0.6, 0.80))
    changed.obs[-1, 4:7] = [0.3, 0.5, 0.02]  # the last shown frame: the cube far from the hole
    assert teacher.label([SegmentPair(first, changed, "a")])[0].y != 1.0


def test_simulated_vlm_at_image_level_reads_the_last_step_like_the_real_image_labeler():
    teacher = SimulatedVLM(TeacherConfig(), 0, "metaworld/sweep-into", 1, "image")
    first, second = _sweep_segment((0.6, 0.62)), _sweep_segment((0.6, 0.80))
    assert teacher.label([SegmentPair(first, second, "a")])[0].y == 1.0  # B's last frame: cube near the hole
    for k in (0, 9, 18):  # unshown steps, the first one included
        changed = _sweep_segment((0.6, 0.80))
        changed.obs[k, 4:7] = [0.3, 0.5, 0.02]
        assert teacher.label([SegmentPair(first, changed, "a")])[0].y == 1.0
    changed = _sweep_segment((0.6, 0.80))
    changed.obs[-1, 4:7] = [0.3, 0.5, 0.02]
    assert teacher.label([SegmentPair(first, changed, "a")])[0].y != 1.0


def test_image_level_misreads_more_than_the_video_level():
    """One still frame: the perception noise x image_noise_scale and the threshold x image_threshold_scale."""
    config = TeacherConfig(noise_scale=0.1, image_noise_scale=2.0, image_threshold_scale=3.5)  # small: no clipping
    video = SimulatedVLM(config, 0, "metaworld/sweep-into", 1, "video")
    image = SimulatedVLM(config, 0, "metaworld/sweep-into", 1, "image")
    exact = SimulatedVLM(replace(config, noise_scale=0.0), 0, "metaworld/sweep-into", 1, "video")
    frames = _sweep_segment((0.65, 0.75)).obs[5:15]  # mid-task, away from completion 0 and 1
    truth = exact.perceive(frames)[0]
    video_error, image_error = video.perceive(frames)[0] - truth, image.perceive(frames)[0] - truth
    assert np.abs(video_error).max() > 0.01
    np.testing.assert_allclose(image_error, 2.0 * video_error, atol=1e-9)  # the same frame, the same draw
    # a last-frame gap of 0.1 completion (14.5 mm of the cube's 0.145 m): above the threshold 0.07, below 3.5 x
    quiet = replace(config, noise_scale=0.0, score_noise=0.0)
    pair = SegmentPair(_sweep_segment((0.6, 0.70)), _sweep_segment((0.6, 0.7145)), "g")
    assert SimulatedVLM(quiet, 0, "metaworld/sweep-into", 1, "video").label([pair])[0].y == 1.0
    assert SimulatedVLM(quiet, 0, "metaworld/sweep-into", 1, "image").label([pair])[0].y == 0.5


def test_simulated_vlm_follows_the_prompt_rules():
    teacher = _sweep_teacher(noise_scale=0.0, score_noise=0.0)
    # both clips look like the start: no preference, whatever happens in the hidden arm
    untouched = SegmentPair(_sweep_segment((0.56, 0.56)), _sweep_segment((0.55, 0.55), hand_x=0.2), "u")
    assert teacher.label([untouched])[0].y == 0.5
    # a difference below the perceptual threshold: no preference; above it: the clip that gets further
    near = SegmentPair(_sweep_segment((0.6, 0.700)), _sweep_segment((0.6, 0.703)), "n")
    assert teacher.label([near])[0].y == 0.5
    far = SegmentPair(_sweep_segment((0.6, 0.80)), _sweep_segment((0.6, 0.66)), "f")
    label = teacher.label([far])[0]
    assert label.y == 0.0
    # its scores are the perceived completion of the shown frames: rising along clip A, rounded to 0.1
    assert list(label.scores[0]) == sorted(label.scores[0]) and label.scores[0][-1] > label.scores[0][0]
    assert all(abs(10 * s - round(10 * s)) < 1e-9 for s in label.scores[0])


def test_simulated_vlm_depth_confusion_makes_a_cube_beside_the_hole_look_in_it():
    from corerl.tasks.visible import visible_state

    view = visible_state("metaworld/sweep-into")
    sight = view.line_of_sight()
    beside = np.zeros((20, 39), np.float32)
    beside[:, 36:39] = [0.0, 0.84, 0.02]
    beside[:, 4:7] = beside[:, 36:39] + 0.1 * sight  # 10 cm from the hole, along the line of sight
    across = beside.copy()
    side = np.cross(sight, [0.0, 0.0, 1.0])
    across[:, 4:7] = across[:, 36:39] + 0.1 * side / np.linalg.norm(side)  # 10 cm across it
    pair = SegmentPair(Segment(0, 0, across, np.zeros((20, 4)), None, np.zeros(20)),
                       Segment(0, 0, beside, np.zeros((20, 4)), None, np.zeros(20)), "d")  # fmt: skip
    assert _sweep_teacher(noise_scale=0.0).label([pair])[0].y == 1.0  # the one along the line of sight looks done
    assert _sweep_teacher(noise_scale=0.0, confusions=False).label([pair])[0].y == 0.5  # equally far, truly


def test_simulated_vlm_shares_are_not_forced_and_differ_by_task():
    shares = {}
    for task in ("metaworld/sweep-into", "metaworld/button-press"):
        buffer = collect(task, 8, 0, episode_length=200)
        view = BufferView(buffer)
        from corerl.truth import GroundTruth

        truth = GroundTruth(buffer)
        pairs = [truth.pair(p) for p in UniformSampler(20, np.random.default_rng(1)).sample(view, 300)]
        labels = SimulatedVLM(TeacherConfig(), 0, task).label(pairs)
        stats = label_stats(pairs, labels)
        shares[task] = (stats["correct_pct"], stats["incorrect_pct"], stats["no_preference_pct"])
        gaps = [p.second.progress.mean() - p.first.progress.mean() for p in pairs]  # counted here: a tie (1e-6)
        truth = [0 if abs(gap) <= 1e-6 else np.sign(gap) for gap in gaps]  # has no correct decision
        picked = [0 if lab.y == 0.5 else 1 if lab.y == 1.0 else -1 for lab in labels]
        counted = (
            sum(t == y != 0 for t, y in zip(truth, picked, strict=True)),
            sum(y != 0 and t != y for t, y in zip(truth, picked, strict=True)),
            picked.count(0),
        )
        assert shares[task] == pytest.approx(tuple(100 * c / 300 for c in counted))
    a, b = shares.values()
    assert max(abs(x - y) for x, y in zip(a, b, strict=True)) > 5.0, shares


def test_the_score_rank_correlation_is_undefined_without_a_rank_order_and_warns_nothing():
    varying = SegmentPair(seg([0.1, 0.2, 0.3, 0.4]), seg([0.5, 0.6, 0.7, 0.8]), "a")
    flat = SegmentPair(seg([0.3] * 4), seg([0.3] * 4), "b")

    def scored(first, second):
        return Preference(1.0, None, None, "test", scores=(tuple(first), tuple(second)))

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        monotone = label_stats([varying], [scored([1, 2, 3, 4], [5, 6, 7, 9])])
        reversed_ = label_stats([varying], [scored([9, 7, 6, 5], [4, 3, 2, 1])])
        constant_scores = label_stats([varying], [scored([5] * 4, [5] * 4)])
        constant_progress = label_stats([flat], [scored([1, 2, 3, 4], [5, 6, 7, 8])])
    assert monotone["score_spearman"] == pytest.approx(1.0)
    assert reversed_["score_spearman"] == pytest.approx(-1.0)
    assert np.isnan(constant_scores["score_spearman"]) and np.isnan(constant_progress["score_spearman"])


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


@pytest.mark.slow
def test_simulated_vlm_mean_over_the_7_metaworld_tasks_is_fig5s_but_no_preference_pinned_at_37():
    """The calibration of docs/offline-stand-ins.md: `corerl teacher-stats` settings (400 pairs, 20 episodes, seed 0)
    on the 7 MetaWorld tasks average to Fig. 5 (51.5 / 15.0 / 33.5 %, rho 0.48) within 3 points and 0.1, while the
    tasks themselves spread (their shares are not forced). No preference is the exception, pinned at its measured
    37.0 % (2026-12-20): with button-press as MetaWorld's top-down button the expert presses early and the button
    stays down, so 68 % of that task's pairs tie in true progress and it answers no preference on 61.5 %
    (docs/evidence/teacher-ties.py); the teacher is deliberately not re-tuned for one task."""
    from corerl.analysis.standalone import label_rollout_pairs

    tasks = ["soccer", "sweep-into", "drawer-open", "button-press", "dial-turn", "hammer", "peg-insert"]
    stats = []
    for task in tasks:
        _, _, pairs, labels = label_rollout_pairs(f"metaworld/{task}", TeacherConfig(), 400, 20, 20, 0)
        stats.append(label_stats(pairs, labels))
    mean = {k: np.mean([s[k] for s in stats]) for k in ("correct_pct", "incorrect_pct", "no_preference_pct")}
    assert mean["correct_pct"] == pytest.approx(51.5, abs=3)
    assert mean["incorrect_pct"] == pytest.approx(15.0, abs=3)
    assert mean["no_preference_pct"] == pytest.approx(37.0, abs=1)  # the paper's 33.5 + 3.5: see above
    assert np.mean([s["score_spearman"] for s in stats]) == pytest.approx(0.48, abs=0.1)
    correct = [s["correct_pct"] for s in stats]
    assert max(correct) - min(correct) > 20  # button-press's shallow press is hard to see, peg-insert's peg is not
