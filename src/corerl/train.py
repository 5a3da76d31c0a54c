"""The training loop of Algorithm 1: collect, update SAC, run the method's hooks, evaluate, log, checkpoint."""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import torch

from corerl.config import TrainConfig, from_dict, to_json
from corerl.errors import CheckpointError
from corerl.methods import Method, get_method
from corerl.rl.buffer import ReplayBuffer
from corerl.rl.sac import SAC
from corerl.runlog import ProgressBar, RunLog
from corerl.tasks import make_task, task_spec

CHECKPOINT = "checkpoints/latest.pt"
EVAL_SEED_OFFSET = 1_000_003  # evaluation envs are seeded seed + this (SB3 reference learner too)


class Trainer:
    """Owns one run: its task instances, SAC, replay buffer, method hooks and run folder.

    Args:
        config: Resolved configuration.
        run_dir: Run folder (created; must not hold another run unless resuming).
        resume: Continue from ``run_dir``'s checkpoint.
    """

    def __init__(self, config: TrainConfig, run_dir: Path, resume: bool = False, method: Method | None = None):
        self.config = config
        self.run_dir = Path(run_dir)
        self.method: Method = method or get_method(config.method)
        self.spec = task_spec(config.task)
        torch.set_num_threads(config.torch_threads)
        self.device = torch.device(config.device)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        self.task = make_task(config.task, config.seed)
        self.eval_task = make_task(config.task, config.seed + EVAL_SEED_OFFSET)
        self.sac = SAC(self.spec.observation_dim, self.spec.action_dim, config.sac, self.device, self.generator)
        reward_names = tuple(dict.fromkeys((*self.spec.env_reward_names, *self.method.reward_weights)))
        needs_frames = self.method.needs_frames
        needs_sim = needs_frames if self.method.needs_sim_states is None else self.method.needs_sim_states
        sim_dim = len(self.task.sim_state()) if needs_sim else None
        self.buffer = ReplayBuffer(
            min(config.buffer_capacity, config.steps),
            self.spec.observation_dim,
            self.spec.action_dim,
            reward_names,
            self.device,
            self.generator,
            frame_shape=(config.frame_size, config.frame_size, 3) if needs_frames else None,
            sim_state_dim=sim_dim,
        )
        self.reward_weights = torch.tensor(
            [self.method.reward_weights.get(name, 0.0) for name in reward_names], device=self.device
        )
        self.reward_sources: dict = {}  # component -> fn(indices) -> rewards, for new transitions and relabels
        self.plugins: dict = {}  # reward modules etc.: state_dict/load_state_dict/summary, optional before_training
        self.batch_reward = None  # optional fn(batch, step) -> reward [B] or None, replacing the stored reward
        self._render_task = None
        self.success_history: list[bool] = []
        self.initialized = False
        if not resume:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            if (self.run_dir / CHECKPOINT).exists():
                raise CheckpointError(f"{self.run_dir} already holds a run; use --resume or another --out")
        self.hooks = self.method.build_hooks(self)
        self.step = 0
        self.episode = 0
        self.eval_history: list[tuple[int, float, float]] = []
        self.wall_s = 0.0
        self.last_eval_progress = 0.0
        self.eval_progress: list[float] = []  # mean ground-truth progress at the end of each evaluation's episodes
        if resume:
            self._load_checkpoint()
        else:
            (self.run_dir / "config.json").write_text(to_json(config))
        self.log = RunLog(self.run_dir, config.tensorboard, resume_step=self.step if resume else None)

    @property
    def render_task(self):
        """A task instance used only to re-render saved states at full size (VLM queries)."""
        if self._render_task is None:
            self._render_task = make_task(self.config.task, self.config.seed + 2 * EVAL_SEED_OFFSET)
        return self._render_task

    def relabel(self, name: str) -> None:
        """Recompute reward component ``name`` over the whole buffer from its registered source."""
        source = self.reward_sources[name]
        self.buffer.relabel(name, lambda idx: torch.as_tensor(source(idx.cpu().numpy()), device=self.device))

    def recent_indices(self, episodes: int) -> np.ndarray:
        """Buffer indices of the last ``episodes`` training episodes."""
        stored = self.buffer.episode[: self.buffer.size]
        return np.flatnonzero(stored >= self.episode - episodes)

    def recent_success(self, episodes: int) -> float:
        """Training success rate over the last ``episodes`` episodes."""
        recent = self.success_history[-episodes:]
        return float(np.mean(recent)) if recent else 0.0

    # -- the loop ------------------------------------------------------------------------------------------------
    def run(self, until: int | None = None) -> dict:
        """Train up to ``until`` (default: ``config.steps``) steps; returns the summary when the run is complete."""
        cfg = self.config
        stop = cfg.steps if until is None else min(until, cfg.steps)
        bar = ProgressBar(cfg.steps, self.step, cfg.progress_bar and stop > self.step)
        metrics: dict[str, torch.Tensor] = {}
        updates_since_row = 0
        row_clock, row_step = time.perf_counter(), self.step
        next_eval = (self.step // cfg.eval_every + 1) * cfg.eval_every
        next_checkpoint = (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        obs = None
        pending = 0  # newest transitions whose method reward components are not computed yet (never sampled)
        if not self.initialized:
            start = time.perf_counter()
            for plugin in list(self.plugins.values()):
                if hasattr(plugin, "before_training"):
                    plugin.before_training()
            self.initialized = True
            self.wall_s += time.perf_counter() - start  # the initial formal-reward search is part of the run's cost
            row_clock = time.perf_counter()
        sources = [(self.buffer.reward_index(k), fn) for k, fn in self.reward_sources.items()]
        columns = {
            name: self.buffer.reward_index(name) for name in ("formal", "residual") if name in self.buffer.reward_names
        }
        try:
            # a stop inside an episode runs on to the episode's end, where checkpoints are taken
            while (self.step < stop or obs is not None) and self.step < cfg.steps:
                if obs is None:
                    obs = self.task.reset()
                    if self.buffer.sim_states is not None:
                        self.buffer.add_episode_state(self.episode, self.task.episode_state())
                    ep_return, ep_success, ep_progress = 0.0, False, 0.0
                    ep_parts = dict.fromkeys(columns, 0.0)
                if self.step < cfg.random_steps:
                    action = self.rng.uniform(-1.0, 1.0, self.spec.action_dim).astype(np.float32)
                else:
                    action = self.sac.act(torch.as_tensor(obs, device=self.device)).cpu().numpy()
                result = self.task.step(action)
                frame = self.task.render(cfg.frame_size) if self.buffer.frames is not None else None
                sim = self.task.sim_state() if self.buffer.sim_states is not None else None
                rewards = self._transition_rewards(result.rewards)
                self.buffer.add(
                    obs,
                    action,
                    result.observation,
                    result.terminated,
                    rewards,
                    self.episode,
                    frame,
                    sim,
                    result.progress,
                )
                pending += 1
                episode_ends = result.terminated or result.truncated or self.step + 1 >= cfg.steps
                hook_due = any(h.due(self.step + 1) for h in self.hooks)
                must_flush = pending >= self.buffer.size and self.step + 1 > cfg.random_steps  # nothing else to sample
                if pending and (pending >= cfg.reward_batch or episode_ends or hook_due or not sources or must_flush):
                    if sources:  # formal/residual of the new transitions from the current models, in one batch
                        idx = (self.buffer.pos - pending + np.arange(pending)) % self.buffer.capacity
                        for col, fn in sources:
                            values = torch.as_tensor(fn(idx), dtype=torch.float32, device=self.device)
                            self.buffer.rewards[torch.as_tensor(idx, device=self.device), col] = values
                        for name, col in columns.items():
                            ep_parts[name] += float(self.buffer.rewards[idx, col].sum())
                    pending = 0
                ep_return += result.rewards["env_dense"]
                ep_success |= result.success
                ep_progress = result.progress
                obs = result.observation
                self.step += 1
                bar.advance()

                if self.step > cfg.random_steps:
                    batch = self.buffer.sample(cfg.sac.batch_size, self.reward_weights, exclude_newest=pending)
                    if self.batch_reward is not None:  # e.g. PEBBLE's entropy reward while pre-training
                        replaced = self.batch_reward(batch, self.step)
                        if replaced is not None:
                            batch = batch._replace(reward=replaced)
                    out = self.sac.update(batch)
                    for key, value in out.items():
                        metrics[key] = metrics[key] + value if key in metrics else value
                    updates_since_row += 1
                for hook in self.hooks:
                    if hook.due(self.step):
                        self.log.scalars(
                            self.step, {f"{hook.name}/{k}": v for k, v in hook.run(self, self.step).items()}
                        )

                if result.terminated or result.truncated or self.step >= cfg.steps:
                    obs = None
                    self.episode += 1
                    self.success_history.append(bool(ep_success))
                    now = time.perf_counter()
                    row = {
                        "step": self.step,
                        "episode": self.episode,
                        "return": round(ep_return, 4),
                        "success": int(ep_success),
                        "progress": round(ep_progress, 4),
                        **{f"{k}_return": round(v, 4) for k, v in ep_parts.items()},
                    }
                    if "feedback" in self.plugins:
                        row["labels"] = len(self.plugins["feedback"].store)
                    if updates_since_row:  # the one host sync per episode
                        row.update({k: round(float(v) / updates_since_row, 6) for k, v in metrics.items()})
                    metrics, updates_since_row = {}, 0
                    if self.step >= next_eval or self.step >= cfg.steps:
                        success, ret = self.evaluate(cfg.eval_episodes)
                        self.eval_history.append((self.step, success, ret))
                        self.eval_progress.append(self.last_eval_progress)
                        row.update(eval_success=success, eval_return=round(ret, 4))
                        bar.show(success=f"{success:.2f}")
                        next_eval = (self.step // cfg.eval_every + 1) * cfg.eval_every
                    self.wall_s += now - row_clock
                    row["steps_per_s"] = round((self.step - row_step) / max(now - row_clock, 1e-9), 1)
                    row["wall_s"] = round(self.wall_s, 1)
                    self.log.row(row)
                    row_clock, row_step = time.perf_counter(), self.step
                    if self.step >= next_checkpoint or self.step >= stop:
                        self.save_checkpoint()
                        next_checkpoint = (self.step // cfg.checkpoint_every + 1) * cfg.checkpoint_every
        finally:
            bar.close()
        if self.step >= cfg.steps:
            return self.finish()
        return {}

    def _transition_rewards(self, env_rewards: dict[str, float]) -> dict[str, float]:
        # components produced by hooks (formal, residual) start at 0 and are relabelled by their hooks
        return {name: env_rewards.get(name, 0.0) for name in self.buffer.reward_names}

    # -- evaluation --------------------------------------------------------------------------------------------
    def evaluate(self, episodes: int, video_size: int | None = None) -> tuple[float, float]:
        """Success rate and mean dense return of the deterministic policy over ``episodes`` episodes.

        With ``video_size`` the frames of the first episode (robot visible) are kept in ``self.last_video``.
        """
        successes, returns, frames, progress = [], [], [], []
        for episode in range(episodes):
            obs, done, solved, total = self.eval_task.reset(), False, False, 0.0
            while not done:
                action = self.sac.act(torch.as_tensor(obs, device=self.device), deterministic=True)
                result = self.eval_task.step(action.cpu().numpy())
                if video_size is not None and episode == 0:
                    frames.append(self.eval_task.render(video_size, hide_robot=False))
                obs, done = result.observation, result.terminated or result.truncated
                solved |= result.success
                total += result.rewards["env_dense"]
            successes.append(solved)
            returns.append(total)
            progress.append(result.progress)
        self.last_video = frames
        self.last_eval_progress = float(np.mean(progress))
        return float(np.mean(successes)), float(np.mean(returns))

    # -- end of run ------------------------------------------------------------------------------------------------
    def finish(self) -> dict:
        """Write the video and ``summary.json``; returns the summary."""
        cfg = self.config
        video = None
        if cfg.video:
            from corerl.video import write_mp4

            self.evaluate(1, video_size=cfg.video_size)
            video = write_mp4(self.run_dir / "videos" / "final.mp4", self.last_video, fps=30)
        summary = build_summary(self, video)
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        self.log.close()
        return summary

    # -- checkpoints -------------------------------------------------------------------------------------------
    def save_checkpoint(self) -> None:
        """Atomically write everything needed to continue this run exactly (called at episode ends)."""
        path = self.run_dir / CHECKPOINT
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            "step": self.step,
            "episode": self.episode,
            "wall_s": self.wall_s,
            "eval_history": self.eval_history,
            "sac": self.sac.state_dict(),
            "buffer": self.buffer.state_dict(),
            "rng": self.rng.bit_generator.state,
            "generator": self.generator.get_state(),
            "task": self.task.state_dict(),
            "eval_task": self.eval_task.state_dict(),
            "config": asdict(self.config),
            "plugins": {name: plugin.state_dict() for name, plugin in self.plugins.items()},
            "initialized": self.initialized,
            "success_history": self.success_history,
            "eval_progress": self.eval_progress,
        }
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        os.replace(tmp, path)

    def _load_checkpoint(self) -> None:
        path = self.run_dir / CHECKPOINT
        if not path.exists():
            raise CheckpointError(f"no checkpoint to resume at {path}")
        state = torch.load(path, map_location=self.device, weights_only=False)
        missing = {"step", "sac", "buffer"} - set(state) | (set(self.plugins) - set(state.get("plugins", {})))
        if missing:
            raise CheckpointError(
                f"{path} was written by an incompatible version (missing {', '.join(sorted(missing))})"
            )
        self.step, self.episode, self.wall_s = state["step"], state["episode"], state["wall_s"]
        self.eval_history = [tuple(e) for e in state["eval_history"]]
        self.sac.load_state_dict(state["sac"])
        self.buffer.load_state_dict(state["buffer"])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"].cpu() if self.device.type == "cpu" else state["generator"])
        self.task.load_state_dict(state["task"])
        self.eval_task.load_state_dict(state["eval_task"])
        for name, plugin in self.plugins.items():
            plugin.load_state_dict(state["plugins"][name])
        self.initialized = state.get("initialized", True)  # checkpoints of older versions: no initial search
        self.success_history = list(state.get("success_history", []))
        self.eval_progress = list(state.get("eval_progress", []))  # absent in checkpoints of older versions


def steps_to_reach(history: list[tuple[int, float, float]], level: float) -> int | None:
    """First evaluated step whose success rate is at least ``level`` (None if never)."""
    return next((step for step, success, _ in history if success >= level), None)


def build_summary(trainer: Trainer, video: Path | None) -> dict:
    """The run's ``summary.json`` content."""
    history = trainer.eval_history
    final = history[-1] if history else (trainer.step, math.nan, math.nan)
    summary = {
        "task": trainer.config.task,
        "method": trainer.method.name,
        "paper_row": trainer.method.paper_row,
        "seed": trainer.config.seed,
        "metric": trainer.spec.metric,
        "steps": trainer.step,
        "final_eval_success": final[1],
        "final_eval_return": final[2],
        "best_eval_success": max((s for _, s, _ in history), default=math.nan),
        "steps_to_80pct_success": steps_to_reach(history, 0.8),
        "eval_curve": [
            {"step": s, "success": v, "return": r, "progress": p}
            for (s, v, r), p in zip(history, trainer.eval_progress, strict=False)
        ],
        "wall_hours": round(trainer.wall_s / 3600, 4),
        "steps_per_s": round(trainer.step / max(trainer.wall_s, 1e-9), 1),
        "video": str(video.relative_to(trainer.run_dir)) if video else None,
    }
    from corerl.modules import plugin_summaries

    extra = plugin_summaries(trainer)
    summary.update(extra)
    summary["labels"] = extra.get("labels", 0)
    summary["images_sent"] = extra.get("images_sent", 0)
    summary["tokens"] = extra.get("vlm_tokens", 0) + extra.get("llm_tokens", 0)
    summary["cost_usd"] = round(extra.get("vlm_cost_usd", 0.0) + extra.get("llm_cost_usd", 0.0), 6)
    summary["env_steps_total"] = trainer.step + extra.get("formal_init_steps", 0)  # policy + candidate trainings
    summary["offline_stand_ins"] = [
        name for name, flag in (("teacher", "teacher_offline"), ("proposer", "proposer_offline")) if extra.get(flag)
    ]
    return summary


def load_run_config(run_dir: Path) -> TrainConfig:
    """The resolved config a run folder was started with."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise CheckpointError(f"{run_dir} is not a run folder (no config.json)")
    return from_dict(json.loads(path.read_text()))
