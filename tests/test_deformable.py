"""The MuJoCo ports of Fold Cloth, Straighten Rope and Pass Water: spaces, stability, experts, progress, rendering."""

import json

import numpy as np
import pytest
from scipy.stats import spearmanr

from corerl.baselines_sb3 import gym_env
from corerl.cli import main
from corerl.errors import ConfigError
from corerl.tasks import goal_images, make_task, task_names, task_spec
from corerl.tasks.deformable import ROPE_LENGTH, WATER_TARGET

DEFORMABLE = ("deformable/fold-cloth", "deformable/straighten-rope", "deformable/pass-water")
DIMS = {"deformable/fold-cloth": (111, 2, 3), "deformable/straighten-rope": (36, 6, 40),
        "deformable/pass-water": (7, 1, 75)}  # fmt: skip


def test_registry_lists_the_ports_and_names_why_softgym_is_missing():
    names = task_names()
    assert all(n in names for n in DEFORMABLE)
    with pytest.raises(ConfigError, match="unavailable here: softgym"):
        task_spec("softgym/fold-cloth")


@pytest.mark.parametrize("name", DEFORMABLE)
def test_spaces_match_the_paper(name):
    spec = task_spec(name)
    assert (spec.observation_dim, spec.action_dim, spec.episode_length) == DIMS[name]
    assert spec.metric == "return" and spec.vlm_image_size == (240 if "rope" in name else 360)
    task = make_task(name, 0)
    obs = task.reset()
    assert obs.shape == (spec.observation_dim,) and obs.dtype == np.float32


@pytest.mark.parametrize("name", DEFORMABLE)
def test_gymnasium_check_env_passes(name):
    from gymnasium.utils.env_checker import check_env

    check_env(gym_env(name, 0), skip_render_check=True)


@pytest.mark.parametrize(("name", "episodes"), [(DEFORMABLE[0], 6), (DEFORMABLE[1], 6), (DEFORMABLE[2], 3)])
def test_random_policy_episodes_stay_finite_and_bounded(name, episodes):
    task = make_task(name, 3)
    rng = np.random.default_rng(0)
    for _ in range(episodes):
        task.reset()
        done = False
        while not done:
            result = task.step(rng.uniform(-1, 1, task.spec.action_dim))
            obs, done = result.observation, result.truncated
            assert np.all(np.isfinite(obs)) and np.abs(obs).max() < 5.0  # metres: nothing flew away
            assert 0.0 <= result.progress <= 1.0
        if name == "deformable/straighten-rope":
            assert task.end_to_end() <= 1.02 * ROPE_LENGTH  # stretching past the rest length is prevented
        if name == "deformable/pass-water":
            assert obs[5] + obs[6] == pytest.approx(1.0)


@pytest.mark.parametrize("name", DEFORMABLE)
def test_scripted_expert_reaches_the_goal_and_progress_rises(name):
    task = make_task(name, 1)
    for _ in range(2):
        obs, progress, done, solved_at = task.reset(), [], False, None
        while not done:
            result = task.step(task.expert_action(obs))
            obs, done = result.observation, result.truncated
            progress.append(result.progress)
            if result.success and solved_at is None:
                solved_at = len(progress)
        assert solved_at is not None and progress[solved_at - 1] == 1.0
        assert spearmanr(np.arange(solved_at), progress[:solved_at]).statistic >= 0.9
        if name == "deformable/fold-cloth":
            assert task.corner_error() < 0.03
        if name == "deformable/straighten-rope":
            assert task.end_to_end() / ROPE_LENGTH >= 0.9
        if name == "deformable/pass-water":
            assert abs(obs[0] - WATER_TARGET) <= 0.05 and obs[6] <= 0.05


HIDDEN = {"deformable/fold-cloth": slice(0, 3), "deformable/straighten-rope": slice(30, 36)}  # the pickers


@pytest.mark.parametrize("name", DEFORMABLE)
def test_the_visible_quantity_rises_along_the_expert_from_the_frames_alone(name):
    """The simulated VLM's view of a deformable task reads what the top-down frames show (particles, rope points,
    cup, marker, spheres): its completion rises along the scripted expert to "looks done" at success, the reader
    takes no env reward (the perceived answers do not change when every segment's env reward is garbage), and
    neither the reading nor the perception noise moves with the hidden pickers."""
    import inspect

    from corerl.config import TeacherConfig
    from corerl.feedback.teachers import SimulatedVLM
    from corerl.tasks.visible import read_frames, visible_state
    from corerl.types import Segment, SegmentPair

    view = visible_state(name)
    assert "reward" not in inspect.signature(read_frames).parameters
    assert list(inspect.signature(view.read).parameters)[:2] == ["obs", "view"]
    task = make_task(name, 1)
    obs, rows, solved_at = task.reset(), [], None
    rows.append(obs)
    while solved_at is None or len(rows) <= solved_at:
        result = task.step(task.expert_action(obs))
        obs = result.observation
        rows.append(obs)
        if result.success and solved_at is None:
            solved_at = len(rows) - 1
    rows = np.array(rows)
    completion = view.completion(read_frames(view, rows, confusions=False))
    assert completion[0] <= 0.15 and completion[solved_at] >= 0.9
    assert spearmanr(np.arange(solved_at + 1), completion[: solved_at + 1]).statistic >= 0.9

    teacher = SimulatedVLM(TeacherConfig(), 0, name)
    moved = rows.copy()
    if name in HIDDEN:
        moved[:, HIDDEN[name]] += 0.25  # the pickers elsewhere: nothing in view changes
    assert np.array_equal(teacher.perceive(rows)[0], teacher.perceive(moved)[0])
    assert np.array_equal(teacher.perceive(rows)[1], teacher.perceive(moved)[1])
    rng = np.random.default_rng(0)
    length = 3

    def pair(i, env_reward):
        a, b = rng.choice(len(rows) - length + 1, 2, replace=False)
        clip = [rows[a : a + length], rows[b : b + length]]
        return SegmentPair(*(Segment(0, 0, c, np.zeros((length, 1)), None, env_reward(length)) for c in clip), str(i))

    pairs = [pair(i, lambda n: np.zeros(n)) for i in range(20)]
    rng, junk = np.random.default_rng(0), np.random.default_rng(1)  # the same clips, garbage env rewards
    garbage = [pair(i, lambda n: junk.normal(0, 1e3, n)) for i in range(20)]
    honest, noisy = teacher.label(pairs), teacher.label(garbage)
    assert [(p.y, p.scores) for p in honest] == [(p.y, p.scores) for p in noisy]


def test_progress_is_below_one_without_success():
    task = make_task("deformable/straighten-rope", 0)
    task.reset()
    result = task.step(np.zeros(6))
    assert not result.success and result.progress < 1.0


def test_abrupt_moves_spill_water_and_the_reward_counts_it():
    task = make_task("deformable/pass-water", 0)
    obs, total = task.reset(), 0.0
    for _ in range(75):
        result = task.step(np.array([1.0 if obs[0] < WATER_TARGET else -1.0]))
        obs, total = result.observation, total + result.rewards["env_dense"]
    assert obs[6] > 0.05  # bang-bang control spills
    distance = abs(WATER_TARGET - obs[0])
    assert result.rewards["env_dense"] == pytest.approx(-10 * obs[6] - distance, abs=1e-5)


@pytest.mark.parametrize("name", DEFORMABLE)
def test_frames_hide_the_picker_and_rerender_exactly(name):
    task = make_task(name, 0)
    obs = task.reset()
    task.step(task.expert_action(obs))
    frame = task.render(64)
    assert frame.shape == (64, 64, 3) and frame.std() > 0
    sim, episode = task.sim_state(), task.episode_state()
    visible = task.render(64, hide_robot=False)
    if name == "deformable/pass-water":
        assert np.array_equal(frame, visible)  # no picker in this scene: hiding changes nothing
    else:
        # hidden = the same scene rendered with the pickers (mocap bodies) carried far out of view
        nq, nv, nm = task.model.nq, task.model.nv, task.model.nmocap
        away = sim.copy()
        away[nq + nv : nq + nv + 3 * nm] = np.tile([50.0, 50.0, -50.0], nm)
        assert np.array_equal(task.render_state(away, episode, 64, hide_robot=False), frame)
        assert np.any(frame != visible)  # and they are in view when shown
    task.step(task.expert_action(obs))
    assert np.array_equal(task.render_state(sim, episode, 64), frame)
    start, goal = goal_images(name, 64)
    assert start.shape == goal.shape == (64, 64, 3) and not np.array_equal(start, goal)


def test_env_dense_runs_on_the_rope_and_its_final_evaluation_replays_from_the_checkpoint(tmp_path):
    run = tmp_path / "rope"
    code = main(
        ["train", "--preset", "rope-water", "--task", "deformable/straighten-rope", "--method", "env-dense",
         "--steps", "400", "--random-steps", "200", "--eval-every", "400", "--eval-episodes", "1",
         "--sac.batch-size", "64", "--sac.hidden-units", "64", "--torch-threads", "1",
         "--no-video", "--no-tensorboard", "--no-progress-bar", "--out", str(run)]
    )  # fmt: skip
    summary = json.loads((run / "summary.json").read_text())
    assert code == 0 and summary["steps"] == 400 and summary["metric"] == "return"
    # replay the final evaluation from the checkpoint written right after it: the same policy on a fresh eval env,
    # each step's reward recomputed from the rope's end-to-end distance (capped at 1.1 rope lengths)
    import torch

    from corerl.config import SACConfig
    from corerl.rl.sac import SAC
    from corerl.trainer import CHECKPOINT, EVAL_SEED_OFFSET

    state = torch.load(run / CHECKPOINT, map_location="cpu", weights_only=False)
    config = state["config"]
    spec = task_spec("deformable/straighten-rope")
    sac = SAC(spec.observation_dim, spec.action_dim, SACConfig(**config["sac"]), torch.device("cpu"),
              torch.Generator().manual_seed(0))  # fmt: skip
    sac.load_state_dict(state["sac"])
    task = make_task("deformable/straighten-rope", config["seed"] + EVAL_SEED_OFFSET)
    obs, done, total, rewards = task.reset(), False, 0.0, []
    while not done:
        result = task.step(sac.act(torch.as_tensor(obs), deterministic=True).numpy())
        assert result.rewards["env_dense"] == pytest.approx(min(task.end_to_end(), 1.1 * ROPE_LENGTH), abs=1e-9)
        obs, done, total = result.observation, result.truncated, total + result.rewards["env_dense"]
        rewards.append(result.rewards["env_dense"])
    assert len(rewards) == spec.episode_length
    assert summary["final_eval_return"] == pytest.approx(total, rel=1e-6)


def test_descriptions_are_the_papers():
    assert task_spec("deformable/fold-cloth").description == (
        "to fold the cloth diagonally from the top left corner to the bottom right corner"
    )
    assert task_spec("deformable/straighten-rope").description == "to straighten the blue rope"
    assert task_spec("deformable/pass-water").description.startswith("to move the container, which holds water")
