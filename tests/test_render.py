import mujoco
import numpy as np

from corerl.tasks import goal_images, make_task


def _run(task, steps, seed=0):
    rng = np.random.default_rng(seed)
    task.reset()
    for _ in range(steps):
        task.step(rng.uniform(-1, 1, 4).astype(np.float32))


def test_rerender_from_saved_state_is_pixel_identical():
    live = make_task("metaworld/drawer-open", seed=5)
    fresh = make_task("metaworld/drawer-open", seed=99)
    fresh.reset()  # a different episode: other drawer placement
    saved = []
    live.reset()
    rng = np.random.default_rng(0)
    for t in range(60):
        live.step(rng.uniform(-1, 1, 4).astype(np.float32))
        if t % 20 == 19:
            saved.append((live.sim_state(), live.episode_state(), live.render(300), live.render(64)))
    for sim, episode, frame300, frame64 in saved:
        np.testing.assert_array_equal(fresh.render_state(sim, episode, 300), frame300)
        np.testing.assert_array_equal(fresh.render_state(sim, episode, 64), frame64)
    # re-rendering leaves the fresh task's own episode untouched
    before = fresh.render(64)
    fresh.render_state(*saved[0][:2], 64)
    np.testing.assert_array_equal(fresh.render(64), before)


def _set_ball_height(task, dz):
    m, d = task.env.model, task.env.data
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "soccer_ball")
    adr = m.jnt_qposadr[m.body_jntadr[body]]
    d.qpos[adr + 2] += dz
    mujoco.mj_forward(m, d)


def test_images_are_upright():
    task = make_task("metaworld/soccer", seed=0)
    task.reset()
    _set_ball_height(task, -5.0)  # ball out of view: background
    background = task.render(128).astype(int)
    rows = []
    for dz in (5.0, 0.12):  # back on the table, then raised 12 cm
        _set_ball_height(task, dz)
        changed = np.abs(task.render(128).astype(int) - background).sum(-1) > 40
        assert changed.sum() > 10
        rows.append(np.nonzero(changed)[0].mean())
    assert rows[1] < rows[0] - 3, "an object raised in the world must move towards the top of the image"


def test_robot_is_hidden_and_shown_on_request():
    task = make_task("metaworld/button-press", seed=0)
    obs = task.reset()
    for _ in range(40):  # the expert brings the gripper to the button, into view
        obs = task.step(task.expert_action(obs)).observation
    hidden, shown = task.render(96), task.render(96, hide_robot=False)
    assert hidden.shape == (96, 96, 3) and hidden.dtype == np.uint8
    assert (np.abs(hidden.astype(int) - shown.astype(int)).sum(-1) > 30).mean() > 0.01


def test_several_envs_in_one_process_render_independently():
    a, b = make_task("metaworld/drawer-open", seed=0), make_task("metaworld/hammer", seed=0)
    _run(a, 10)
    first = a.render(64)
    _run(b, 10)
    other = b.render(64)
    assert np.array_equal(a.render(64), first)
    assert not np.array_equal(first, other)
    solo = make_task("metaworld/hammer", seed=0)
    _run(solo, 10)
    np.testing.assert_array_equal(solo.render(64), other)


def test_start_and_goal_images_differ():
    start, goal = goal_images("metaworld/drawer-open", 64)
    assert start.shape == goal.shape == (64, 64, 3)
    assert np.abs(start.astype(int) - goal.astype(int)).mean() > 1.0
