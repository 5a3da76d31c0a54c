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
    precision: str = "float32"
    """Matmul precision of the gradient update: float32; bfloat16 (autocast: the hidden-to-hidden matmuls run in bf16,
    while each network's input and output layers, the losses, the parameters and Adam stay float32); or auto (bfloat16
    on a CPU with AMX tiles or a CUDA GPU that supports bf16, float32 elsewhere). Acting and evaluation run in
    float32."""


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
    """The formal reward is clipped to [-clip, clip] (paper: 0.5); the offline proposer writes programs within it."""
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
    """cnn (RL-VLM-F's 4-layer CNN, MetaWorld), resnet18 (deformable tasks) or mlp (PEBBLE's state-action MLP)."""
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
class PretrainConfig:
    """PEBBLE's unsupervised pre-training (used by CLIP Score, RL-VLM-F, PrefVLM and ERL-VLM, as in the paper)."""

    unsup_steps: int = 9_000
    """Steps after the random steps during which SAC maximises the k-NN state-entropy reward (MetaWorld: 9000)."""
    knn_k: int = 5
    """k of the k-NN state-entropy estimate (PEBBLE: 5)."""
    normalize: bool = True
    """Divide the entropy reward by its running standard deviation (PEBBLE does)."""
    reset_update: int = 100
    """Gradient steps on the learned reward right after the critic is reset at the end of pre-training."""


@dataclass
class RatingConfig:
    """ERL-VLM's rating-based reward learning (absolute ratings of single frames)."""

    classes: int = 2
    """Rating classes: 2 (bad, good; ERL-VLM's MetaWorld setting) or 3 (bad, average, good)."""
    loss: str = "mae"
    """mae (ERL-VLM's default) or ce over the class probabilities."""
    temperature: float = 30.0
    """Sharpness k of the class logits -k (r - lower)(r - upper)."""
    class_weights: bool = True
    """Weight each rating by its class's inverse frequency."""
    stratified: bool = True
    """Minibatches keep the label set's class shares."""
    noise: float = 0.15
    """Offline rater: standard deviation of the noise added to true progress before it is binned into a rating."""


@dataclass
class SimilarityConfig:
    """PrefVLM's labeler: a VLM's image-text similarity summed over each segment, then RIME noise filtering."""

    scorer: str = "simulated"
    """simulated (offline stand-in from true progress) or checkpoint (a local embedding model, see ``checkpoint``)."""
    checkpoint: str = ""
    """Local folder of a CLIP-style model (transformers or open_clip layout) for scorer=checkpoint (paper: LIV)."""
    score_spearman: float = 0.3
    """Simulated scorer: Spearman rho of the per-frame similarity with true progress."""
    rime_alpha: float = 0.5
    """RIME: weight of the running max KL in the trust threshold -ln(x) + alpha x."""
    rime_beta_init: float = 3.0
    """RIME: initial weight of the KL variance term of the threshold."""
    rime_beta_min: float = 1.0
    """RIME: final weight of the KL variance term."""
    rime_decay_updates: int = 30
    """RIME: reward updates over which beta falls linearly from its initial to its final value."""
    rime_flip_tau: float = 0.001
    """RIME: labels whose KL exceeds -ln(tau) are flipped for training."""
    human_finetune: bool = False
    """PrefVLM's human relabelling and VLM fine-tuning of the filtered labels (needs a person; not implemented)."""


@dataclass
class CodegenConfig:
    """Eureka and Text2Reward: reward code chosen by short policy trainings, refined over the FRM's searches."""

    candidate_steps: int = 4_750
    """Env steps of the short SAC training that scores each candidate (task completion, F_c); the paper gives no
    value, this is CoRe's F_c budget per candidate (19000 / 4)."""
    feedback: str = "critique"
    """Text2Reward's feedback between rounds: critique (offline, written from success and progress statistics) or
    human (the terminal shows the rollout video's path and reads the feedback text)."""
    clip: float = 1.0
    """The generated reward is clipped to [-clip, clip] (programs must return values in [-1, 1])."""


@dataclass
class ClipScoreConfig:
    """CLIP Score (Rocamonde et al.): reward = similarity of the current frame's and the task text's embeddings."""

    checkpoint: str = ""
    """Local folder of a CLIP model in the transformers layout (no weights can be downloaded)."""
    baseline_weight: float = 0.0
    """Goal-baseline regularisation alpha in [0, 1] (0 = plain cosine similarity)."""
    baseline_text: str = "a robot arm on a table"
    """The baseline prompt b of the regularisation (the direction g - b is kept with weight alpha)."""
    image_size: int = 224
    """Side of the frames rendered for the CLIP image encoder."""


def _baseline_rrm(**changes: Any) -> Any:
    return field(default_factory=lambda: ResidualConfig(**changes))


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
    pebble: PretrainConfig = field(default_factory=PretrainConfig)
    """Unsupervised pre-training of the VLM-feedback baselines."""
    rlvlmf: ResidualConfig = _baseline_rrm(
        segment=1, kl_weight=0.0, max_feedback=5_000, queries_per_session=40, batch_size=64, clip=1.0
    )
    """RL-VLM-F's reward learning: single-frame pairs, 40 per session every 4000 steps, 5.0K labels (Table 3)."""
    erlvlm: ResidualConfig = _baseline_rrm(
        segment=1, kl_weight=0.0, max_feedback=4_900, queries_per_session=50, query_every=5_000, batch_size=64, clip=1.0
    )
    """ERL-VLM's reward learning: single-frame ratings, 50 per session every 5000 steps, 4.9K labels (Table 3)."""
    rating: RatingConfig = field(default_factory=RatingConfig)
    """ERL-VLM's rating loss and offline rater."""
    prefvlm: ResidualConfig = _baseline_rrm(
        segment=50,
        kl_weight=0.0,
        max_feedback=21_000,
        queries_per_session=215,
        query_every=5_000,
        architecture="mlp",
        batch_size=128,
        clip=1.0,
    )
    """PrefVLM's reward learning: 50-step segments, a state MLP (PEBBLE), 21.0K labels / 2.1M images (Table 3)."""
    similarity: SimilarityConfig = field(default_factory=SimilarityConfig)
    """PrefVLM's similarity labeler and RIME filter."""
    codegen: CodegenConfig = field(default_factory=CodegenConfig)
    """Eureka / Text2Reward settings (their proposer and searches are ``frm``'s)."""
    clip_score: ClipScoreConfig = field(default_factory=ClipScoreConfig)
    """CLIP Score settings."""


_RESNET = {"architecture": "resnet18", "batch_size": 8}

PRESETS: dict[str, dict[str, Any]] = {
    "metaworld": {},
    "quick": {
        "steps": 30_000,
        "eval_every": 5_000,
        "eval_episodes": 5,
        "checkpoint_every": 10_000,
        "frm": {"init_steps": 4_000, "update_every": 7_500, "searches": 5},
        "rrm": {"query_every": 2_000, "max_feedback": 200},
        "pebble": {"unsup_steps": 2_000},
        "rlvlmf": {"query_every": 2_000, "max_feedback": 600},
        "erlvlm": {"query_every": 2_500, "max_feedback": 550},
        "prefvlm": {"query_every": 2_500, "max_feedback": 2_400},
        "codegen": {"candidate_steps": 500},
        "sac": {"precision": "auto"},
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
        "pebble": {"unsup_steps": 250},
        "rlvlmf": {"query_every": 1_000, "queries_per_session": 50, "max_feedback": 500, **_RESNET},
        "erlvlm": {"query_every": 1_000, "queries_per_session": 50, "max_feedback": 750, **_RESNET},
        "prefvlm": {"query_every": 1_000, "queries_per_session": 120, "max_feedback": 1_790, "segment": 3},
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
        "rlvlmf": {"query_every": 5_000, "queries_per_session": 100, "max_feedback": 2_000, **_RESNET},
        "erlvlm": {"query_every": 5_000, "queries_per_session": 50, "max_feedback": 900, **_RESNET},
        "prefvlm": {"query_every": 5_000, "queries_per_session": 216, "max_feedback": 4_100},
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
        "pebble": {"unsup_steps": 200, "reset_update": 5},
        "rlvlmf": {"query_every": 250, "queries_per_session": 4, "max_feedback": 12, "max_epochs": 2},
        "erlvlm": {"query_every": 250, "queries_per_session": 6, "max_feedback": 18, "max_epochs": 2},
        "prefvlm": {"query_every": 250, "queries_per_session": 8, "max_feedback": 24, "segment": 10, "max_epochs": 2},
        "codegen": {"candidate_steps": 200},
        "clip_score": {"image_size": 32},
    },
}
"""Named settings applied on top of the defaults: ``metaworld`` (paper tables), ``cloth`` and ``rope-water`` (paper
tables for the deformable tasks), ``quick`` (a 2-core laptop budget: the README's main job), ``smoke`` (tests).

The baselines' label budgets are the paper's Table 3 (labels and images per task family) with the query schedules of
their public code (RL-VLM-F: 40 per 4000 steps; ERL-VLM: 50 per 5000; PrefVLM: PEBBLE's 5000-step interval);
``quick`` keeps their per-session counts and halves the intervals, as it does for CoRe."""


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
        ("ResidualConfig", "architecture"): ("cnn", "resnet18", "mlp"),
        ("RatingConfig", "loss"): ("mae", "ce"),
        ("SimilarityConfig", "scorer"): ("simulated", "checkpoint"),
        ("CodegenConfig", "feedback"): ("critique", "human"),
        ("ProviderConfig", "provider"): ("openai", "gemini", "vllm", "sglang", "ollama", "llamacpp"),
        ("ProviderConfig", "cache"): ("use", "replay", "off"),
        ("SACConfig", "precision"): ("float32", "bfloat16", "auto"),
    }
    for (cls, name), valid in choices.items():
        if type(config).__name__ == cls and getattr(config, name) not in valid:
            raise ConfigError(f"unknown {name} {getattr(config, name)!r}; valid: {', '.join(valid)}")
    if isinstance(config, RatingConfig) and config.classes not in (2, 3):
        raise ConfigError(f"rating classes must be 2 or 3, got {config.classes}")
    if isinstance(config, PretrainConfig) and (config.unsup_steps < 0 or config.knn_k <= 0):
        raise ConfigError("pebble.unsup_steps must be >= 0 and pebble.knn_k > 0")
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
