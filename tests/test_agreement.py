"""``corerl agreement``: Cohen's kappa, the confusion table, and the command on stores built here."""

import json

import numpy as np
import pytest

from corerl.analysis.agreement import agreement, cohen_kappa, confusion
from corerl.cli import main
from corerl.errors import ConfigError
from corerl.preferences import PreferenceStore
from corerl.types import NO_PREFERENCE, PREFER_FIRST, PREFER_SECOND, Preference, Segment, SegmentPair

F, N, S = PREFER_FIRST, NO_PREFERENCE, PREFER_SECOND


def test_kappa_of_the_textbook_example():
    # Wikipedia's example: 50 items, yes/yes 20, no/no 15, A yes B no 5, A no B yes 10 -> kappa 0.4
    a = [1.0] * 20 + [0.0] * 15 + [1.0] * 5 + [0.0] * 10
    b = [1.0] * 20 + [0.0] * 15 + [0.0] * 5 + [1.0] * 10
    assert cohen_kappa(a, b) == pytest.approx(0.4)
    assert cohen_kappa(a, b, classes=(0.0, 1.0)) == pytest.approx(0.4)
    assert confusion(a, b, (0.0, 1.0)).tolist() == [[15, 10], [5, 20]]
    assert confusion(a, b).tolist() == [[15, 0, 10], [0, 0, 0], [5, 0, 20]]


def test_kappa_of_perfect_and_of_independent_labels():
    labels = [F, N, S, S, F, N, S]
    assert cohen_kappa(labels, labels) == 1.0
    assert cohen_kappa([S] * 5, [S] * 5) == 1.0  # one shared class: p_e = 1
    assert np.isnan(cohen_kappa([], []))
    rng = np.random.default_rng(0)
    a, b = rng.choice(list((F, N, S)), size=(2, 20_000))
    assert abs(cohen_kappa(a, b)) < 0.03
    with pytest.raises(ValueError, match="not one of"):
        cohen_kappa([0.3], [0.0])


def _pair(i: int, reward_first: float, reward_second: float) -> SegmentPair:
    def segment(reward: float) -> Segment:
        return Segment(i, i, np.zeros((5, 39), np.float32), np.zeros((5, 4), np.float32), None, np.full(5, reward))

    return SegmentPair(segment(reward_first), segment(reward_second), f"q{i}")


def _store(folder, labels: dict[int, float], source: str, extra: dict[int, tuple[float, str]] | None = None) -> None:
    store = PreferenceStore(folder / "preferences.sqlite")
    for i, y in labels.items():  # the second segment of pair i has the higher return when i is odd
        store.add(_pair(i, float(i % 2 == 0), float(i % 2)), Preference(y, None, None, source))
    for i, (y, other_source) in (extra or {}).items():
        store.add(_pair(i, 0.0, 1.0), Preference(y, None, None, other_source))
    store.close()


A_LABELS = [F, F, F, F, S, S, S, S, N, N]
B_LABELS = [S, F, F, F, F, S, S, S, F, N]  # three flipped


def _two_stores(tmp_path):
    human, other = tmp_path / "human", tmp_path / "other"
    _store(human, {**dict(enumerate(A_LABELS)), 10: F}, "human")  # q10 only here
    _store(other, {**dict(enumerate(B_LABELS)), 11: S}, "simulated-vlm-video")  # q11 only there
    return human, other


def test_the_command_against_another_folder(tmp_path, capsys):
    human, other = _two_stores(tmp_path)
    assert main(["agreement", str(human), "--against", str(other)]) == 0
    out = capsys.readouterr().out
    # p_o = 7/10; p_e = .4 * .5 + .2 * .1 + .4 * .4 = .38; kappa = .32 / .62
    assert out.splitlines()[0] == (
        "agreement: 10 pairs, human vs simulated-vlm-video: Cohen's kappa 0.516, identical 70.0 %"
    )
    rows = [line.split()[-3:] for line in out.splitlines()[2:5]]
    assert rows == [["3", "0", "1"], ["1", "1", "0"], ["1", "0", "3"]]
    assert out.splitlines()[-1] == "left out: 1 only in a, 1 only in b"

    assert main(["agreement", str(human), "--against", str(other), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["kappa"] == pytest.approx(0.32 / 0.62)
    assert result["pairs"] == 10 and result["agreement_pct"] == pytest.approx(70.0)
    assert result["confusion"] == [[3, 0, 1], [1, 1, 0], [1, 0, 3]]
    assert result["classes"] == ["first", "no preference", "second"]
    assert result["left_out"] == {"unlabelled_by_b": 0, "only_in_a": 1, "only_in_b": 1}


def test_against_an_offline_teacher(tmp_path):
    folder = tmp_path / "labels"
    # the scripted teacher prefers the higher return: q0, q2 first, q1, q3 second; the human disagrees on q3
    _store(folder, {0: F, 1: S, 2: F, 3: F}, "human", extra={4: (S, "scripted")})
    with pytest.raises(ConfigError, match="several sources; pick one with --source: human, scripted"):
        agreement(folder, "scripted")
    result = agreement(folder, "scripted", source="human")
    assert result["source_b"] == "scripted" and result["pairs"] == 4
    assert result["confusion"] == [[2, 0, 1], [0, 0, 0], [0, 0, 1]]
    assert result["kappa"] == pytest.approx((0.75 - 0.5) / 0.5)
    with pytest.raises(ConfigError, match="give --task"):
        agreement(folder, "simulated", source="human")
    simulated = agreement(folder, "simulated", source="human", task="metaworld/drawer-open")
    assert simulated["source_b"] == "simulated-vlm-video" and simulated["pairs"] == 4


@pytest.mark.parametrize("case", ["missing", "empty", "no-such-source", "bad-against", "no-common-pair"])
def test_unusable_stores_are_one_line_and_exit_code_2(case, tmp_path, capsys):
    folder, args = tmp_path / "run", []
    folder.mkdir()
    if case == "empty":
        PreferenceStore(folder / "preferences.sqlite").close()
    elif case != "missing":
        _store(folder, {0: F}, "human")
    if case == "no-such-source":
        args = ["--source", "vlm:gpt-4o", "--against", "scripted"]
    if case == "bad-against":
        args = ["--against", str(tmp_path / "nowhere")]
    if case == "no-common-pair":
        _store(tmp_path / "other", {5: F}, "human")
        args = ["--against", str(tmp_path / "other")]
    assert main(["agreement", str(folder), *args]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert len(captured.err.splitlines()) == 1 and captured.err.startswith("corerl: error: ")
    assert not (case == "missing" and (folder / "preferences.sqlite").exists())  # nothing created


def test_the_teacher_follows_the_runs_config(tmp_path):
    import dataclasses

    from corerl.config import TrainConfig, to_json

    folder = tmp_path / "run"
    _store(folder, {0: F, 1: S, 2: N}, "simulated-vlm-video")
    config = TrainConfig(seed=3)
    config = dataclasses.replace(config, teacher=dataclasses.replace(config.teacher, eps_equal=10.0))
    (folder / "config.json").write_text(to_json(config))
    result = agreement(folder, "scripted")  # returns differ by less than 10 x margin: "no preference" throughout
    assert result["confusion"] == [[0, 1, 0], [0, 1, 0], [0, 1, 0]]
    assert result["kappa"] == 0.0 and result["agreement_pct"] == pytest.approx(100 / 3)


def test_an_rl_vlm_f_run_is_compared_with_the_image_level_stand_in(tmp_path):
    from corerl.config import TrainConfig, to_json

    for method, level in (("rl-vlm-f", "image"), ("core", "video")):
        folder = tmp_path / method
        _store(folder, {0: F, 1: S, 2: N}, "human")
        (folder / "config.json").write_text(to_json(TrainConfig(method=method, task="metaworld/drawer-open")))
        assert agreement(folder, "simulated")["source_b"] == f"simulated-vlm-{level}"


def test_against_visible_the_stand_in_without_noise_prefers_only_what_the_frames_show(tmp_path, capsys):
    from corerl.config import TrainConfig, to_json

    def segment(handle_x: float, i: int) -> Segment:
        obs = np.zeros((20, 39), np.float32)
        obs[:, 4] = handle_x  # drawer-open reads the handle's distance to its open position (the goal, at 0)
        obs[:, 0] = np.linspace(0, 0.1 * i, 20)  # the arm moves, and is not what a VLM is asked about
        return Segment(i, i, obs, np.zeros((20, 4), np.float32), np.zeros(20), np.zeros(20))

    folder = tmp_path / "run"
    store = PreferenceStore(folder / "preferences.sqlite")
    closed, opened = 0.19, 0.03  # the table's start and done readings
    pairs = [(closed, closed + 0.001, S), (closed, closed, F), (closed, opened, S), (opened, closed, S)]
    for i, (x0, x1, y) in enumerate(pairs):
        store.add(SegmentPair(segment(x0, i), segment(x1, i + 1), f"q{i}"), Preference(y, None, None, "sim"))
    store.close()
    (folder / "config.json").write_text(to_json(TrainConfig(method="core", task="metaworld/drawer-open")))
    assert main(["agreement", str(folder), "--against", "visible"]) == 0
    out = capsys.readouterr().out
    assert "sim vs simulated-vlm-video without noise" in out.splitlines()[0]
    rows = [line.split()[-3:] for line in out.splitlines()[2:5]]
    assert rows == [["0", "1", "0"], ["0", "0", "0"], ["1", "1", "1"]]  # the last pair: A chose the closed drawer
    assert (
        out.splitlines()[-1]
        == "pairs whose shown frames look alike (B: no preference): 2, given a preference by A: 2 (100.0 %)"
    )


def test_against_truth_splits_the_incorrect_labels_into_the_worse_segment_and_a_preference_on_a_tie(tmp_path, capsys):
    def segment(progress: float | None, i: int) -> Segment:
        values = None if progress is None else np.full(5, progress)
        return Segment(i, i, np.zeros((5, 39), np.float32), np.zeros((5, 4), np.float32), values, np.zeros(5))

    # (progress of the first, of the second, the stored label): counted by hand below
    pairs = [
        (0.1, 0.5, S), (0.5, 0.1, F), (0.2, 0.9, S),  # correct: 3
        (0.1, 0.5, F),  # the worse segment: 1
        (0.0, 0.0, F), (0.0, 0.0, S), (1.0, 1.0, S),  # a preference where progress ties: 3
        (0.0, 0.0, N), (0.3, 0.6, N),  # no preference: 2 (one on a tie)
        (None, 0.4, S),  # no progress recorded: left out
    ]  # fmt: skip
    folder = tmp_path / "run"
    store = PreferenceStore(folder / "preferences.sqlite")
    for i, (p0, p1, y) in enumerate(pairs):
        store.add(SegmentPair(segment(p0, i), segment(p1, i), f"q{i}"), Preference(y, None, None, "sim"))
    store.close()
    result = agreement(folder, "truth")
    assert result["pairs"] == 9 and result["left_out"]["unlabelled_by_b"] == 1
    assert result["confusion"] == [[1, 1, 1], [0, 1, 1], [0, 2, 2]]  # rows: stored, columns: truth (F, tie, S)
    from corerl.analysis.agreement import truth_shares

    shares = truth_shares(result)
    assert shares == pytest.approx(
        {"correct": 300 / 9, "wrong_order": 100 / 9, "tie_decided": 300 / 9, "no_preference": 200 / 9, "tied": 400 / 9}
    )
    assert main(["agreement", str(folder), "--against", "truth"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("agreement: 9 pairs, sim vs ground truth (mean progress)")
    assert out[-2] == (
        "correct 33.3 %, incorrect 44.4 % (the worse segment 11.1 %, a preference where progress ties 33.3 %), "
        "no preference 22.2 %; pairs whose progress ties: 44.4 %"
    )
    assert out[-1] == "left out: 1 unlabelled by b"
    # the same shares as the run's own label statistics (summary.json's labels_against_truth), which count the
    # preferences on a tie as incorrect
    from corerl.analysis.labels import stored_label_stats

    stats = stored_label_stats(PreferenceStore(folder / "preferences.sqlite"))
    assert stats["correct_pct"] == pytest.approx(shares["correct"], abs=1e-3)
    assert stats["incorrect_pct"] == pytest.approx(shares["wrong_order"] + shares["tie_decided"], abs=1e-3)
