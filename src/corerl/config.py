"""Run configuration: one dataclass per part, paper settings as defaults, named presets.

Every field has a docstring (the string literal right below it); they are the CLI's ``--help``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import json
import textwrap
from dataclasses import dataclass, field
from functools import cache
from typing import Any

from corerl.errors import ConfigError


@dataclass
class SACConfig:
    """Soft Actor-Critic (paper table "Hyperparameters for policy learning")."""

    hidden_layers: int = 2
    """Hidden layers of actor and critic MLPs."""
    hidden_units: int = 256
    """Units per hidden layer."""
    lr: float = 3e-4
    """Adam learning rate of actor and critics."""
    alpha_lr: float = 1e-4
    """Adam learning rate of the log-temperature (PEBBLE/BPref value; the paper does not list one)."""
    batch_size: int = 512
    """Transitions per gradient step."""
    init_temperature: float = 0.1
    """Initial entropy temperature alpha."""
    gamma: float = 0.99
    """Discount factor."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    target_update_every: int = 2
    """Gradient steps between target-critic updates."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log standard deviation."""


@dataclass
class ProviderConfig:
    """An OpenAI-compatible LLM/VLM endpoint (OpenAI, Gemini's compatible endpoint, vLLM, SGLang, Ollama, ...)."""

    provider: str = "openai"
    """Preset that fills base_url, model, key variable and prices: openai, gemini, vllm, sglang, ollama, llamacpp."""
    base_url: str = ""
    """Endpoint URL; empty = the preset's."""
    model: str = ""
    """Model id (logged per run); empty = the preset's (paper: gpt-4.1-mini, gemini-2.0-flash, Qwen3-VL-8B)."""
    api_key_env: str = ""
    """Environment variable holding the API key (keys are never read from configs); empty = the preset's."""
    timeout_s: float = 120.0
    """Per-request timeout in seconds."""
    max_retries: int = 6
    """Retries on 429 / 5xx / timeouts / connection errors / malformed bodies (never on other 4xx)."""
    backoff_s: float = 1.0
    """First retry delay; doubles per retry, with 0-25 % jitter, unless the server says when to retry."""
    max_backoff_s: float = 60.0
    """Longest single retry delay."""
    concurrency: int = 8
    """Requests in flight at once."""
    requests_per_minute: float = 0.0
    """Client-side rate limit (0 = none)."""
    temperature: float = 0.0
    """Sampling temperature."""
    max_tokens: int = 1500
    """Completion-token cap per request (also the worst case the budget reserves)."""
    price_input_per_mtok: float = -1.0
    """Dollars per million input tokens; negative = the preset's price table."""
    price_output_per_mtok: float = -1.0
    """Dollars per million output tokens; negative = the preset's price table."""
    image_tokens: int = 1000
    """Input tokens reserved per image before a request (an upper bound; actual usage is charged after)."""
    budget_usd: float = 10.0
    """Hard dollar cap for the run: a request that could cross it is not sent (BudgetExceeded)."""
    cache: str = "use"
    """Query cache: use (read and write), replay (a miss is an error, no requests), off."""
    cache_path: str = ""
    """sqlite file of the query cache; empty = ``query_cache.sqlite`` in the run folder (share one to reuse)."""
    check_images: bool = True
    """Before the first VLM query, check that the backend really sees images (text-only servers ignore them)."""


@dataclass
class TeacherConfig:
    """Where preference labels come from (paper: a VLM; offline: a calibrated simulated VLM or B-Pref's teacher)."""

    teacher: str = "simulated"
    """simulated (offline VLM stand-in from ground-truth progress), scripted (B-Pref), vlm (a real VLM)."""
    frames_per_clip: int = 3
    """Frames of each segment shown to the VLM (paper: 3)."""
    correct: float = 0.515
    """Simulated VLM: share of correct labels on uniformly sampled pairs (paper Fig. 5, video level)."""
    incorrect: float = 0.150
    """Simulated VLM: share of incorrect labels on uniformly sampled pairs."""
    score_spearman: float = 0.48
    """Simulated VLM: Spearman rho of its per-frame completion scores with true progress (paper: 0.48)."""
    score_clip_noise: float = 0.8
    """Simulated VLM: share of its score noise that is common to the frames of one clip (a VLM misjudges a clip
    as a whole more than it misorders the clip's own frames)."""
    max_no_preference: float = 0.9
    """Simulated VLM: chance of "no preference" for the closest pairs (falls with how different the clips are)."""
    max_error: float = 0.5
    """Simulated VLM: chance of a wrong answer for the closest answered pairs (a coin flip)."""
    beta: float = 0.0
    """Scripted teacher: Bradley-Terry rationality (0 = perfectly rational)."""
    gamma: float = 1.0
    """Scripted teacher: myopic discount of earlier steps (1 = none)."""
    eps_mistake: float = 0.0
    """Scripted teacher: probability of flipping a label."""
    eps_skip: float = 0.0
    """Scripted teacher: skip pairs whose best return is below eps_skip x margin."""
    eps_equal: float = 0.0
    """Scripted teacher: "no preference" when returns differ by less than eps_equal x margin."""
    provider: ProviderConfig = field(default_factory=ProviderConfig)
    """VLM endpoint for teacher=vlm."""


@dataclass
class FormalConfig:
    """Formal Reward Module (paper section 3.1, reward-learning table)."""

    proposer: str = "offline"
    """Who writes reward code: offline (stand-in, no API) or llm (the provider below)."""
    candidates: int = 4
    """Candidates per search (paper: 4)."""
    searches: int = 5
    """Searches in all: the task-completion search before training plus searches-1 preference searches."""
    update_every: int = 25_000
    """M: steps between preference-alignment searches."""
    init_steps: int = 19_000
    """Env steps of the task-completion (F_c) search before training, split evenly over the candidates."""
    init_eval_episodes: int = 3
    """Evaluation episodes that score each candidate of the F_c search."""
    feedback_episodes: int = 10
    """Recent training episodes the policy-feedback statistics cover."""
    clip: float = 0.5
    """The formal reward is clipped to [-clip, clip] (paper: 0.5)."""
    cpu_s: float = 20.0
    """Sandbox CPU seconds per reward-program call."""
    memory_mb: int = 2048
    """Sandbox address-space cap per reward-program worker."""
    provider: ProviderConfig = field(default_factory=ProviderConfig)
    """LLM endpoint for proposer=llm."""


@dataclass
class ResidualConfig:
    """Residual Reward Module (paper section 3.2, reward-learning table)."""

    query_every: int = 4_000
    """N: steps between query sessions (each followed by reward learning and a relabel)."""
    queries_per_session: int = 20
    """H: segment pairs per session."""
    max_feedback: int = 500
    """Labels in all; querying stops there."""
    segment: int = 20
    """Segment length in steps."""
    members: int = 3
    """Reward models in the ensemble."""
    architecture: str = "cnn"
    """cnn (RL-VLM-F's 4-layer CNN, MetaWorld) or resnet18 (deformable tasks)."""
    kl_weight: float = 5.0
    """alpha: weight of the importance-weight KL term (0 = rrm-no-imp)."""
    lr: float = 3e-4
    """Adam learning rate."""
    batch_size: int = 32
    """Pairs per member per gradient step (8 for the ResNet)."""
    max_epochs: int = 10
    """Epochs over the labels per session at most."""
    early_stop_accuracy: float = 0.97
    """Stop a session's training once every member reaches this training accuracy (PEBBLE)."""
    clip: float = 0.5
    """The residual reward is clipped to [-clip, clip] (paper: 0.5)."""


@dataclass
class TrainConfig:
    """The training loop (Algorithm 1's outer loop) and run bookkeeping."""

    task: str = "metaworld/drawer-open"
    """Task name (see ``corerl tasks``)."""
    method: str = "env-dense"
    """Method name (see ``corerl methods``)."""
    steps: int = 500_000
    """Environment steps to train for (one SAC update per step after the random steps)."""
    seed: int = 0
    """Run seed; every random generator of the run is derived from it."""
    random_steps: int = 1_000
    """Initial steps with uniformly random actions and no updates."""
    eval_every: int = 10_000
    """Steps between evaluations (an evaluation also runs at the last step)."""
    eval_episodes: int = 10
    """Episodes per evaluation, deterministic policy, on a separately seeded environment."""
    checkpoint_every: int = 25_000
    """Steps between checkpoints (rounded up to an episode end; one is also written at the end)."""
    reward_batch: int = 50
    """New transitions whose formal/residual rewards are computed together (sandbox and CNN calls are batched);
    SAC never samples a transition before its rewards are in."""
    buffer_capacity: int = 1_000_000
    """Replay-buffer capacity in transitions (the ring buffer wraps beyond it)."""
    frame_size: int = 48
    """Side in pixels of the per-step frames stored for image reward models (used only by methods that need them).
    48 keeps a 500k-step run's frames at 3.5 GB (RL-VLM-F: 300 px, 54 GB at its 200k cap)."""
    video: bool = True
    """Write an mp4 of the final policy into the run folder."""
    video_size: int = 320
    """Side in pixels of the video frames."""
    tensorboard: bool = True
    """Also log to TensorBoard (``tb/`` in the run folder)."""
    torch_threads: int = 2
    """torch CPU threads for the SAC update (the machine's core count is a good start)."""
    device: str = "cpu"
    """torch device for networks and replay buffer (``cpu`` or ``cuda``)."""
    progress_bar: bool = True
    """Show a progress bar with steps/s, ETA and the latest success rate."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC settings."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    """Preference labels (methods that query)."""
    frm: FormalConfig = field(default_factory=FormalConfig)
    """Formal Reward Module (methods with a formal reward)."""
    rrm: ResidualConfig = field(default_factory=ResidualConfig)
    """Residual Reward Module (methods with a residual reward)."""


PRESETS: dict[str, dict[str, Any]] = {
    "metaworld": {},
    "quick": {
        "steps": 30_000,
        "eval_every": 5_000,
        "eval_episodes": 5,
        "checkpoint_every": 10_000,
        "frm": {"init_steps": 4_000, "update_every": 7_500, "searches": 5},
        "rrm": {"query_every": 2_000, "max_feedback": 200},
    },
    "cloth": {
        "steps": 15_000,
        "random_steps": 250,
        "sac": {"hidden_layers": 3, "hidden_units": 1024, "lr": 5e-4, "batch_size": 1024},
        "frm": {"init_steps": 250, "update_every": 2_500},
        "rrm": {
            "query_every": 1_000,
            "queries_per_session": 10,
            "max_feedback": 150,
            "segment": 3,
            "architecture": "resnet18",
            "batch_size": 8,
        },
    },
    "rope-water": {
        "steps": 100_000,
        "frm": {"init_steps": 9_000, "update_every": 25_000},
        "rrm": {
            "query_every": 5_000,
            "queries_per_session": 10,
            "max_feedback": 200,
            "segment": 3,
            "architecture": "resnet18",
            "batch_size": 8,
        },
    },
    "smoke": {
        "steps": 1_000,
        "random_steps": 200,
        "eval_every": 500,
        "eval_episodes": 1,
        "checkpoint_every": 500,
        "video": False,
        "tensorboard": False,
        "progress_bar": False,
        "torch_threads": 1,
        "sac": {"hidden_units": 32, "batch_size": 64},
        "frm": {"init_steps": 400, "update_every": 500, "searches": 3, "candidates": 2, "init_eval_episodes": 1},
        "rrm": {"query_every": 250, "queries_per_session": 4, "max_feedback": 12, "segment": 10, "max_epochs": 2},
    },
}
"""Named settings applied on top of the defaults: ``metaworld`` (paper tables), ``cloth`` and ``rope-water`` (paper
tables for the deformable tasks), ``quick`` (a 2-core laptop budget: the README's main job), ``smoke`` (tests)."""


@cache
def field_docs(cls: type) -> dict[str, str]:
    """Docstrings of a dataclass's fields (the string literal following each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:], strict=False):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        ):
            docs[node.target.id] = " ".join(nxt.value.value.split())
    return docs


def apply_overrides(config: Any, overrides: dict[str, Any]) -> Any:
    """A copy of dataclass ``config`` with nested ``overrides`` applied; unknown keys raise :class:`ConfigError`."""
    changes = {}
    names = {f.name: f for f in dataclasses.fields(config)}
    for key, value in overrides.items():
        if key not in names:
            raise ConfigError(f"unknown setting {key!r} of {type(config).__name__}; valid: {', '.join(names)}")
        current = getattr(config, key)
        changes[key] = apply_overrides(current, value) if dataclasses.is_dataclass(current) else value
    return validate(dataclasses.replace(config, **changes))


def validate(config: Any) -> Any:
    """Check value ranges; raises :class:`ConfigError` with one line naming the bad field."""
    positive = {
        "SACConfig": (
            "hidden_layers",
            "hidden_units",
            "lr",
            "alpha_lr",
            "batch_size",
            "init_temperature",
            "target_update_every",
        ),
        "TrainConfig": (
            "steps",
            "eval_every",
            "eval_episodes",
            "checkpoint_every",
            "buffer_capacity",
            "reward_batch",
            "frame_size",
            "video_size",
            "torch_threads",
        ),
    }.get(type(config).__name__, ())
    for name in positive:
        if getattr(config, name) <= 0:
            raise ConfigError(f"{name} must be > 0, got {getattr(config, name)}")
    if isinstance(config, SACConfig) and not (0 < config.gamma <= 1 and 0 < config.tau <= 1):
        raise ConfigError("gamma and tau must lie in (0, 1]")
    choices = {
        ("TeacherConfig", "teacher"): ("simulated", "scripted", "vlm"),
        ("FormalConfig", "proposer"): ("offline", "llm"),
        ("ResidualConfig", "architecture"): ("cnn", "resnet18"),
        ("ProviderConfig", "provider"): ("openai", "gemini", "vllm", "sglang", "ollama", "llamacpp"),
        ("ProviderConfig", "cache"): ("use", "replay", "off"),
    }
    for (cls, name), valid in choices.items():
        if type(config).__name__ == cls and getattr(config, name) not in valid:
            raise ConfigError(f"unknown {name} {getattr(config, name)!r}; valid: {', '.join(valid)}")
    if isinstance(config, TrainConfig) and config.random_steps < 0:
        raise ConfigError(f"random_steps must be >= 0, got {config.random_steps}")
    return config


def preset(name: str) -> TrainConfig:
    """The :class:`TrainConfig` of a named preset."""
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; valid presets: {', '.join(PRESETS)}")
    return apply_overrides(TrainConfig(), PRESETS[name])


def to_json(config: Any) -> str:
    """The resolved config as JSON text."""
    return json.dumps(dataclasses.asdict(config), indent=2, sort_keys=True)


def from_dict(data: dict[str, Any]) -> TrainConfig:
    """Rebuild a :class:`TrainConfig` from :func:`to_json`'s output."""
    return apply_overrides(TrainConfig(), data)
