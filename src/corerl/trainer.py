"""The training loop of Algorithm 1: collect, flush pending rewards, update SAC, scheduled events, episode end.

The loop names no reward module: it calls the sources and events of the method's modules through
:mod:`corerl.interface`, relabels on their request and checkpoints each of them (``docs/checkpoint.md``).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import time
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch

from corerl import checkpoint
from corerl.config import TrainConfig, from_dict, to_json
from corerl.errors import CheckpointError, ConfigError
from corerl.interface import (
    BeforeTraining,
    BufferView,
    CandidateRun,
    RewardModule,
    RunContext,
    RunInfo,
    readable_env_rewards,
)
from corerl.machine import retain_freed_memory
from corerl.methods import Method, get_method
from corerl.preferences import PreferenceStore
from corerl.provenance import provenance
from corerl.rl.buffer import ReplayBuffer
from corerl.rl.sac import SAC
from corerl.run_setup import RunSetup
from corerl.runlog import COLUMNS, ProgressBar, RunLog
from corerl.summary import build_summary
from corerl.tasks import make_task, task_spec
from corerl.tasks.base import StepResult
from corerl.timing import WallSplit
from corerl.truth import CandidateTruth, GroundTruth

CHECKPOINT = "checkpoints/latest.pt"
EVAL_SEED_OFFSET = 1_000_003  # evaluation envs are seeded seed + this (SB3 reference learner too)


class Trainer:
    """Owns one run: its task instances, SAC, replay buffer, the method's reward modules and the run folder.

    Args:
        config: Resolved configuration.
        run_dir: Run folder (created; must not hold another run unless resuming).
        resume: Continue from ``run_dir``'s checkpoint.
        method: The method to run (default: the registry's ``config.method``).
        command: The command line that started (or resumed) the run, for its provenance record (default: this
            process's).
    """

    def __init__(
        self,
        config: TrainConfig,
        run_dir: Path,
        resume: bool = False,
        method: Method | None = None,
        command: str | None = None,
    ):
        self.config = config
        self.run_dir = Path(run_dir)
        self.method: Method = method or get_method(config.method)
        self.spec = task_spec(config.task, config.task_description)
        torch.set_num_threads(config.torch_threads)
        if config.retain_freed_memory:
            retain_freed_memory()
        self.device = torch.device(config.device)
        torch.manual_seed(config.seed)
        self.rng = np.random.default_rng(config.seed)
        self.generator = torch.Generator(device=self.device).manual_seed(config.seed)
        scene = config.scene
        self.task = make_task(config.task, config.seed, scene.start, scene.disturbance)
        self.eval_task = make_task(config.task, config.seed + EVAL_SEED_OFFSET, scene.start, scene.disturbance)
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
        self.truth = GroundTruth(self.buffer)  # offline teachers and logs only; modules never see it
        self.step, self.episode, self.wall_s = 0, 0, 0.0
        self.timing = WallSplit()
        self.eval_history: list[tuple[int, float, float]] = []
        self.eval_progress: list[float] = []  # mean ground-truth progress at the end of each evaluation's episodes
        self.last_eval_progress = 0.0
        self.success_history: list[bool] = []
        self._ending: _Episode | None = None  # the episode that ends at this step, while the step's events run
        self.critic_reset_steps: list[int] = []  # the step of each critic reset (its count seeds the next)
        self.initialized = False
        self._relabels: list[str] = []
        self._critic_resets: list[int] = []
        self._weight_changes: list[dict[str, float]] = []
        self._preferences: PreferenceStore | None = None
        self._render_task = None
        self.labelers: list = []  # closed at the end of the run (a person's labeling page then says it is done)
        self._clock = time.perf_counter()
        self.bar_label = "train"
        saved = checkpoint.load(self.run_dir / CHECKPOINT, self.device) if resume else None
        if not resume:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            if (self.run_dir / CHECKPOINT).exists():
                raise CheckpointError(f"{self.run_dir} already holds a run; use --resume or another --out")
        self.modules = self._build_modules()  # modules log from their events on, never while being built
        self.sources = {comp: fn for module in self.modules.values() for comp, fn in module.sources().items()}
        self.batch_transforms = [m.batch_transform for m in self.modules.values() if m.batch_transform is not None]
        self.events = [(m, e) for m in self.modules.values() for e in m.schedule()]
        record = provenance(command)
        self.provenance: list[dict] = [record]  # the start's, then each resume's (with the step it resumed at)
        if saved is not None:
            self._restore(saved)
            self.provenance = [*saved.get("provenance", []), {**record, "resumed_at_step": self.step}]
        else:
            (self.run_dir / "config.json").write_text(to_json(config))
        self.log = RunLog(
            self.run_dir,
            config.tensorboard,
            resume_step=saved["step"] if saved else None,
            wandb=config.log,
            config=asdict(config),
        )

    def _build_modules(self) -> dict[str, RewardModule]:
        modules: dict[str, RewardModule] = {}
        for module in self.method.build(RunSetup(self)):
            if module.name in modules:
                raise ConfigError(f"method {self.method.name} has two reward modules named {module.name!r}")
            unknown = set(module.sources()) - set(self.buffer.reward_names)
            if unknown:
                raise ConfigError(f"module {module.name} fills {sorted(unknown)}, not a reward of {self.method.name}")
            modules[module.name] = module
        return modules

    # -- what a module's context asks of the run (corerl.interface.RunHooks) --------------------------------------
    def context(self, name: str, config) -> RunContext:
        """The context of reward module ``name``: its own config section and random stream, no ground truth (the env
        reward columns only for a method whose reward they are)."""
        info = RunInfo(
            self.config.seed,
            self.config.steps,
            self.config.random_steps,
            self.config.frame_size,
            self.config.video_size,
            self.device,
        )
        stream = np.random.default_rng([self.config.seed, zlib.crc32(name.encode())])
        return RunContext(name, config, info, self.spec, self.buffer_view(self.buffer), self.run_dir, stream, self)

    def buffer_view(self, buffer: ReplayBuffer) -> BufferView:
        """What this run's modules see of ``buffer``: the env reward columns only where the method's reward is one."""
        return BufferView(buffer, readable_env_rewards(self.method.reward_weights))

    def preferences(self) -> PreferenceStore:
        """The run's preference store, shared by its modules."""
        if self._preferences is None:
            # each stored segment's progress and env reward are recorded through the truth channel, for analyses
            self._preferences = PreferenceStore(self.run_dir / "preferences.sqlite", truth=self.truth)
        return self._preferences

    def renderer(self):
        """A task instance used only to re-render saved states at full size (VLM queries, CLIP frames)."""
        if self._render_task is None:
            scene = self.config.scene
            self._render_task = make_task(
                self.config.task, self.config.seed + 2 * EVAL_SEED_OFFSET, scene.start, scene.disturbance
            )
        return self._render_task

    def recent_indices(self, episodes: int) -> np.ndarray:
        """Buffer indices of the last ``episodes`` finished training episodes, the one ending at this step included
        (the same episodes :meth:`recent_success` counts; an episode still running is not among them). Before any
        episode has finished: the steps of the running one."""
        stored = self.buffer.episode[: self.buffer.size]
        finished = self.episode + (self._ending is not None)  # episode ids below this are complete
        if finished == 0:
            return np.arange(len(stored))
        return np.flatnonzero((stored >= finished - episodes) & (stored < finished))

    def recent_success(self, episodes: int) -> float:
        """Training success rate over the last ``episodes`` finished episodes (as :meth:`recent_indices`)."""
        history = self.success_history + ([bool(self._ending.success)] if self._ending is not None else [])
        recent = history[-episodes:]
        return float(np.mean(recent)) if recent else 0.0

    def log_scalars(self, step: int, values: dict[str, float]) -> None:
        """A module's metrics, to TensorBoard."""
        self.log.scalars(step, values)

    def request_relabel(self, component: str) -> None:
        """Relabel ``component`` once the current event returns."""
        self._relabels.append(component)

    def request_critic_reset(self, updates: int) -> None:
        """Reset SAC's critics once the current event returns, then ``updates`` gradient steps."""
        self._critic_resets.append(updates)

    def set_reward_weights(self, weights) -> None:
        """Change the SAC reward's component weights once the current event returns (before a requested reset)."""
        unknown = set(weights) - set(self.method.reward_weights)
        if unknown:
            raise ConfigError(f"{sorted(unknown)} are not reward components of {self.method.name}")
        self._weight_changes.append(dict(weights))

    def reward_weight_map(self) -> dict[str, float]:
        """The weight of each of the method's reward components in the reward SAC trains on now."""
        names = self.buffer.reward_names
        return {name: float(self.reward_weights[names.index(name)]) for name in self.method.reward_weights}

    def checkpoint(self) -> None:
        """A module's checkpoint request inside an event (the initial search's progress): saved now."""
        if not self.initialized:  # the time of the search so far (the loop's time is counted at episode ends)
            self._tick()
        self.save_checkpoint()

    def _tick(self) -> None:
        now = time.perf_counter()
        self.wall_s += now - self._clock
        self._clock = now

    def train_candidate(
        self, build, component: str, steps: int, eval_episodes: int, index: int, folder: Path, shared_seed: bool = False
    ) -> CandidateRun:
        """A fresh SAC trained ``steps`` steps on ``component`` from the module ``build(child_context)`` (F_c), seeded
        by the run's seed and ``index`` (or the run's seed alone, ``shared_seed``)."""
        cfg = self.config
        child_config = dataclasses.replace(
            cfg,
            steps=steps,
            random_steps=min(cfg.random_steps, steps // 2),
            eval_every=steps,
            checkpoint_every=steps,
            eval_episodes=eval_episodes,
            video=False,
            tensorboard=False,
            log=dataclasses.replace(cfg.log, wandb=False),
            seed=cfg.seed * 1000 + (0 if shared_seed else index),
        )
        probe = Method(
            "candidate", "", "F_c candidate", {component: 1.0}, build=lambda s: [build(s.context(component, None))]
        )
        shutil.rmtree(folder, ignore_errors=True)  # a training a killed run left unfinished starts again
        child = Trainer(child_config, folder, method=probe, command=self.provenance[-1]["command"])
        child.bar_label = f"F_c candidate {index}"
        summary = child.run()
        size = child.buffer.size
        best = float(child.truth_progress().max()) if size else 0.0
        self.truth.record_candidate(str(folder), CandidateTruth(child.last_eval_progress, best))

        def write_video(path: Path, size: int) -> Path:
            from corerl.video import write_mp4

            child.evaluate(1, video_size=size)
            return write_mp4(path, child.last_video, fps=30)

        return CandidateRun(
            folder,
            float(summary["final_eval_success"]),
            float(np.mean(child.success_history)) if child.success_history else 0.0,
            self.buffer_view(child.buffer),
            child.recent_indices,
            write_video,
        )

    def truth_progress(self) -> np.ndarray:
        """Ground-truth progress of every stored transition (for logs and analyses)."""
        return self.buffer.progress[: self.buffer.size]

    def relabel(self, component: str) -> None:
        """Recompute reward ``component`` over the whole buffer from its module's source."""
        source = self.sources[component]
        with self.timing("relabel"):
            self.buffer.relabel(component, lambda i: torch.as_tensor(source(i.cpu().numpy()), device=self.device))

    def _apply_requests(self) -> None:
        for component in dict.fromkeys(self._relabels):
            self.relabel(component)
        for weights in self._weight_changes:
            for name, weight in weights.items():
                self.reward_weights[self.buffer.reward_index(name)] = weight
        for updates in self._critic_resets:
            self.sac.reset_critic(self.config.seed + 61 + len(self.critic_reset_steps))
            for _ in range(updates):
                self.sac.update(self.buffer.sample(self.config.sac.batch_size, self.reward_weights))
            self.critic_reset_steps.append(self.step)
            self.log.scalars(self.step, {"sac/critic_reset_updates": float(updates)})
        self._relabels.clear()
        self._critic_resets.clear()
        self._weight_changes.clear()

    # -- Algorithm 1 ---------------------------------------------------------------------------------------------
    def run(self, until: int | None = None) -> dict:
        """Train up to ``until`` (default: ``config.steps``) steps; returns the summary when the run is complete.

        A stop inside an episode runs on to the episode's end, where checkpoints are taken.
        """
        cfg = self.config
        stop = cfg.steps if until is None else min(until, cfg.steps)
        bar = ProgressBar(cfg.steps, self.step, cfg.progress_bar and stop > self.step, self.bar_label)
        if not self.initialized:
            self._before_training()
            self.save_checkpoint()  # a run killed before its first periodic checkpoint resumes from here
        self._window = _Window(self.step)
        episode = None
        try:
            while (self.step < stop or episode is not None) and self.step < cfg.steps:
                episode = episode or self._start_episode()
                result = self._collect(episode)
                self._flush_rewards(episode, done=result.terminated or result.truncated)
                self.step += 1
                bar.advance()
                if self.step > cfg.random_steps:
                    self._update(episode)
                ends = result.terminated or result.truncated or self.step >= cfg.steps
                self._ending = episode if ends else None
                self._scheduled_events()
                self._ending = None
                if ends:
                    self._end_episode(episode, bar, stop)
                    episode = None
        finally:
            bar.close()
        return self.finish() if self.step >= cfg.steps else {}

    def _before_training(self) -> None:
        """The events before the first step (the initial formal-reward search): part of the run's cost."""
        self._clock = time.perf_counter()
        for module, event in self.events:
            if isinstance(event, BeforeTraining):
                with self.timing("initial search"):
                    module.on_event(event)
                    self._apply_requests()
        self.initialized = True
        self._tick()

    def _start_episode(self) -> _Episode:
        obs = self.task.reset()
        if self.buffer.sim_states is not None:
            self.buffer.add_episode_state(self.episode, self.task.episode_state())
        return _Episode(obs, dict.fromkeys([c for c in self.sources if f"{c}_return" in COLUMNS], 0.0))

    def _collect(self, episode: _Episode) -> StepResult:
        """One env step with the current policy (uniform actions during the random steps), stored in the buffer."""
        cfg = self.config
        if self.step < cfg.random_steps:
            action = self.rng.uniform(-1.0, 1.0, self.spec.action_dim).astype(np.float32)
        else:
            action = self.sac.act(torch.as_tensor(episode.obs, device=self.device)).cpu().numpy()
        with self.timing("env"):
            result = self.task.step(action)
        with self.timing("render"):
            frame = self.task.render(cfg.frame_size) if self.buffer.frames is not None else None
            sim = self.task.sim_state() if self.buffer.sim_states is not None else None
        # module components start at 0 and are filled by the pending-reward flush
        rewards = {name: result.rewards.get(name, 0.0) for name in self.buffer.reward_names}
        self.buffer.add(
            episode.obs,
            action,
            result.observation,
            result.terminated,
            rewards,
            self.episode,
            frame,
            sim,
            result.progress,
        )
        episode.pending += 1
        episode.ret += result.rewards["env_dense"]
        episode.success |= result.success
        episode.progress = result.progress
        episode.obs = result.observation
        return result

    def _flush_rewards(self, episode: _Episode, done: bool) -> None:
        """Fill the module components of the pending transitions in one batch when a batch is full, the episode
        ends, an event is due next, or nothing else could be sampled (pending transitions are never sampled)."""
        cfg, n = self.config, episode.pending
        if not self.sources:  # nothing to compute: every stored transition can be sampled at once
            episode.pending = 0
            return
        event_due = any(e.due(self.step + 1) for _, e in self.events)
        starving = n >= self.buffer.size and self.step + 1 > cfg.random_steps
        if not n or not (n >= cfg.reward_batch or done or self.step + 1 >= cfg.steps or event_due or starving):
            return
        idx = (self.buffer.pos - n + np.arange(n)) % self.buffer.capacity
        rows = torch.as_tensor(idx, device=self.device)
        with self.timing("reward"):
            self._fill(episode, idx, rows)
        episode.pending = 0

    def _fill(self, episode: _Episode, idx: np.ndarray, rows: torch.Tensor) -> None:
        for component, source in self.sources.items():
            col = self.buffer.reward_index(component)
            self.buffer.rewards[rows, col] = torch.as_tensor(source(idx), dtype=torch.float32, device=self.device)
            if component in episode.parts:
                episode.parts[component] += float(self.buffer.rewards[rows, col].sum())

    def _update(self, episode: _Episode) -> None:
        """One SAC update on a minibatch (never of pending transitions), through the batch-reward transforms."""
        batch = self.buffer.sample(self.config.sac.batch_size, self.reward_weights, exclude_newest=episode.pending)
        for transform in self.batch_transforms:  # e.g. PEBBLE's state entropy while pre-training
            replaced = transform(batch, self.step)
            if replaced is not None:
                batch = batch._replace(reward=replaced)
        with self.timing("update"):
            self._window.add(self.sac.update(batch))

    def _scheduled_events(self) -> None:
        for module, event in self.events:
            if event.due(self.step):
                with self.timing(f"{module.name} events"):
                    metrics = module.on_event(event)
                    self._apply_requests()
                self.log.scalars(self.step, {f"{module.name}/{k}": v for k, v in metrics.items()})

    def _end_episode(self, episode: _Episode, bar: ProgressBar, stop: int) -> None:
        """Log the episode's row (with an evaluation every ``eval_every`` steps) and checkpoint when due."""
        cfg = self.config
        self.episode += 1
        self.success_history.append(bool(episode.success))
        row = {
            "step": self.step,
            "episode": self.episode,
            "return": round(episode.ret, 4),
            "success": int(episode.success),
            "progress": round(episode.progress, 4),
            **{f"{k}_return": round(v, 4) for k, v in episode.parts.items()},
        }
        for module in self.modules.values():
            row.update(module.row())
        row.update(self._window.means())  # the one host sync per episode
        if self.step // cfg.eval_every > self._window.start // cfg.eval_every or self.step >= cfg.steps:
            with self.timing("evaluation"):
                success, ret = self.evaluate(cfg.eval_episodes)
            self.eval_history.append((self.step, success, ret))
            self.eval_progress.append(self.last_eval_progress)
            row.update(eval_success=success, eval_return=round(ret, 4))
            bar.show(success=f"{success:.2f}")
        now = time.perf_counter()
        self.wall_s += now - self._window.clock
        row["steps_per_s"] = round((self.step - self._window.start) / max(now - self._window.clock, 1e-9), 1)
        row["wall_s"] = round(self.wall_s, 1)
        self.log.row(row)
        checkpoint_due = self.step // cfg.checkpoint_every > self._window.start // cfg.checkpoint_every
        self._window = _Window(self.step)
        if checkpoint_due or self.step >= stop:
            self.save_checkpoint()

    # -- evaluation --------------------------------------------------------------------------------------------
    def evaluate(self, episodes: int, video_size: int | None = None) -> tuple[float, float]:
        """Success rate and mean dense return of the deterministic policy over ``episodes`` episodes.

        With ``video_size`` the frames of the first episode (robot visible) are kept in ``self.last_video``.
        """
        from corerl.rollouts import run_episodes

        def act(obs: np.ndarray) -> np.ndarray:
            return self.sac.act(torch.as_tensor(obs, device=self.device), deterministic=True).cpu().numpy()

        measured = run_episodes(act, self.eval_task, episodes, video_size)
        self.last_video = measured.frames
        self.last_eval_progress = float(np.mean(measured.progress))
        return float(np.mean(measured.successes)), float(np.mean(measured.returns))

    # -- end of run ------------------------------------------------------------------------------------------------
    def finish(self) -> dict:
        """Write the video and ``summary.json``; returns the summary."""
        video = None
        if self.config.video:
            from corerl.video import write_mp4

            self.evaluate(1, video_size=self.config.video_size)
            video = write_mp4(self.run_dir / "videos" / "final.mp4", self.last_video, fps=30)
        summary = build_summary(self, video)
        (self.run_dir / "summary.json").write_text(json.dumps(summary, indent=2))
        self.log.close()
        for labeler in self.labelers:
            if callable(getattr(labeler, "close", None)):
                labeler.close()
        return summary

    # -- checkpoints -------------------------------------------------------------------------------------------
    def save_checkpoint(self) -> None:
        """Atomically write everything needed to continue this run exactly (called at episode ends)."""
        with self.timing("checkpoint"):
            checkpoint.save(
                self.run_dir / CHECKPOINT,
                {
                    "step": self.step,
                    "episode": self.episode,
                    "wall_s": self.wall_s,
                    "timing": self.timing.state_dict(),
                    "initialized": self.initialized,
                    "eval_history": [list(e) for e in self.eval_history],
                    "eval_progress": self.eval_progress,
                    "success_history": self.success_history,
                    "critic_reset_steps": self.critic_reset_steps,
                    "reward_weights": self.reward_weight_map(),
                    "rng": self.rng.bit_generator.state,
                    "generator": self.generator.get_state(),
                    "config": asdict(self.config),
                    "sac": self.sac.state_dict(),
                    "buffer": self.buffer.state_dict(),
                    "task": self.task.state_dict(),
                    "eval_task": self.eval_task.state_dict(),
                    "modules": {name: module.state_dict() for name, module in self.modules.items()},
                    "provenance": self.provenance,
                },
            )

    def _restore(self, state: dict) -> None:
        missing = set(self.modules) - set(state["modules"])
        if missing:
            raise CheckpointError(f"{self.run_dir / CHECKPOINT} holds no state for the modules {sorted(missing)}")
        self.step, self.episode, self.wall_s = state["step"], state["episode"], state["wall_s"]
        self.timing.load_state_dict(state.get("timing", {}))  # checkpoints before 0.x have none
        self.initialized = state["initialized"]
        self.eval_history = [tuple(e) for e in state["eval_history"]]
        self.eval_progress = list(state["eval_progress"])
        self.success_history = list(state["success_history"])
        self.critic_reset_steps = list(state.get("critic_reset_steps", [-1] * state.get("critic_resets", 0)))
        for name, weight in state.get("reward_weights", {}).items():  # checkpoints before 0.2: the method's
            self.reward_weights[self.buffer.reward_index(name)] = weight
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"].cpu() if self.device.type == "cpu" else state["generator"])
        self.sac.load_state_dict(state["sac"])
        self.buffer.load_state_dict(state["buffer"])
        self.task.load_state_dict(state["task"])
        self.eval_task.load_state_dict(state["eval_task"])
        for name, module in self.modules.items():
            module.load_state_dict(state["modules"][name])


@dataclass
class _Episode:
    """The training episode in progress."""

    obs: np.ndarray
    parts: dict[str, float]  # sums of the module components that metrics.csv shows (formal_return, ...)
    ret: float = 0.0
    success: bool = False
    progress: float = 0.0  # ground truth at the last step, for the log only
    pending: int = 0  # newest transitions whose module components are not computed yet (never sampled)


@dataclass
class _Window:
    """What happened since the last episode row: SAC's summed metrics (kept as tensors) and the clock."""

    start: int
    clock: float = field(default_factory=time.perf_counter)
    sums: dict[str, torch.Tensor] = field(default_factory=dict)
    updates: int = 0

    def add(self, metrics: dict[str, torch.Tensor]) -> None:
        for key, value in metrics.items():
            self.sums[key] = self.sums[key] + value if key in self.sums else value
        self.updates += 1

    def means(self) -> dict[str, float]:
        return {k: round(float(v) / self.updates, 6) for k, v in self.sums.items()} if self.updates else {}


def load_run_config(run_dir: Path) -> TrainConfig:
    """The resolved config a run folder was started with."""
    path = Path(run_dir) / "config.json"
    if not path.exists():
        raise CheckpointError(f"{run_dir} is not a run folder (no config.json)")
    return from_dict(json.loads(path.read_text()))
