"""Run configuration: one dataclass per part, paper settings as defaults, named presets.

Every field has a docstring (the string literal right below it); they are the CLI's ``--help``. Every field's type
says what it accepts, and is the one source of truth for the CLI and :func:`validate`: a ``Literal`` lists the
choices, an ``Annotated`` number carries its :class:`Range`, a string may carry a :class:`Pattern`.
"""

from __future__ import annotations

import typing
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal


# -- what each field accepts ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Range:
    """The interval a number field accepts (``None`` = unbounded on that side)."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False

    def __contains__(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return not (self.high is not None and (value >= self.high if self.open_high else value > self.high))

    def __str__(self) -> str:
        low, high = _number(self.low), _number(self.high)
        if self.high is None:
            return f"{'>' if self.open_low else '>='} {low}"
        if self.low is None:
            return f"{'<' if self.open_high else '<='} {high}"
        return f"in {'(' if self.open_low else '['}{low}, {high}{')' if self.open_high else ']'}"


@dataclass(frozen=True)
class Pattern:
    """A regular expression a string field must match in full, and what it means in words."""

    regex: str
    meaning: str


def _number(x: float | None) -> str:
    return str(int(x)) if x is not None and float(x).is_integer() else str(x)


Count = Annotated[int, Range(1)]
Natural = Annotated[int, Range(0)]
Positive = Annotated[float, Range(0, open_low=True)]
NonNegative = Annotated[float, Range(0)]
Share = Annotated[float, Range(0, 1)]
Discount = Annotated[float, Range(0, 1, open_low=True)]
Correlation = Annotated[float, Range(-1, 1)]
Seed = Annotated[int, Range(0, 2**31 - 1)]
Url = Annotated[str, Pattern(r"(https?://\S+)?", "empty or an http(s):// URL")]
Device = Annotated[str, Pattern(r"cpu|cuda(:\d+)?", "cpu, cuda or cuda:N")]

TeacherName = Literal["simulated", "scripted", "vlm", "human"]
ProposerName = Literal["offline", "offline-generic", "llm"]
ProviderName = Literal["openai", "gemini", "vllm", "sglang", "ollama", "llamacpp"]
CacheMode = Literal["use", "replay", "off"]
Precision = Literal["float32", "bfloat16", "auto"]
UpdatePath = Literal["fused", "autograd"]
Architecture = Literal["cnn", "resnet18", "mlp"]
RatingClasses = Literal[2, 3]
RatingLoss = Literal["mae", "ce"]
ScorerName = Literal["simulated", "checkpoint"]
CodegenFeedback = Literal["critique", "human"]
StartState = Literal["near", "metaworld"]
CandidateScore = Literal["train", "eval"]
CandidateSeeds = Literal["own", "shared"]
Fusion = Literal["scale", "clip"]
FpRule = Literal["paper", "code"]
OnTimeout = Literal["skip", "pause"]
WandbMode = Literal["auto", "online", "offline"]
Port = Annotated[int, Range(0, 65_535)]

TEACHERS: tuple[str, ...] = typing.get_args(TeacherName)
"""Valid ``teacher.teacher`` values (from the field's type)."""
PROPOSERS: tuple[str, ...] = typing.get_args(ProposerName)
"""Valid ``frm.proposer`` values (from the field's type)."""
PROVIDER_NAMES: tuple[str, ...] = typing.get_args(ProviderName)
"""Valid ``provider`` values of an endpoint (``corerl.feedback.client.PROVIDERS`` holds one preset for each)."""
CACHE_MODES: tuple[str, ...] = typing.get_args(CacheMode)
"""Valid query-cache modes."""


@dataclass
class SACConfig:
    """Soft Actor-Critic (paper table "Hyperparameters for policy learning")."""

    hidden_layers: Count = 2
    """Hidden layers of actor and critic MLPs (paper 2, its code 3)."""
    hidden_units: Count = 256
    """Units per hidden layer."""
    lr: Positive = 3e-4
    """Adam learning rate of actor and critics."""
    alpha_lr: Positive = 1e-4
    """Adam learning rate of the log-temperature (PEBBLE/BPref value; the paper does not list one)."""
    batch_size: Count = 512
    """Transitions per gradient step."""
    init_temperature: Positive = 0.1
    """Initial entropy temperature alpha."""
    gamma: Discount = 0.99
    """Discount factor."""
    tau: Discount = 0.005
    """Polyak rate of the target critics."""
    target_update_every: Count = 2
    """Gradient steps between target-critic updates."""
    log_std_min: float = -5.0
    """Lower bound of the actor's log standard deviation."""
    log_std_max: float = 2.0
    """Upper bound of the actor's log standard deviation."""
    update: UpdatePath = "fused"
    """float32 gradients: fused (hand-derived, faster) or autograd (the reference; always with bfloat16)."""
    precision: Precision = "float32"
    """Matmul precision of the gradient update. bfloat16: autocast, the hidden-to-hidden matmuls run in bf16, while
    each network's input and output layers, the losses, the parameters and Adam stay float32; auto: bfloat16 on a
    CPU with AMX tiles or a CUDA GPU that supports bf16, float32 elsewhere. Acting and evaluation run in float32."""


@dataclass
class ProviderConfig:
    """An OpenAI-compatible LLM/VLM endpoint (OpenAI, Gemini's compatible endpoint, vLLM, SGLang, Ollama, ...)."""

    provider: ProviderName = "openai"
    """Preset that fills base_url, model, key variable and prices (``corerl.feedback.client.PROVIDERS``)."""
    base_url: Url = ""
    """Endpoint URL; empty = the preset's."""
    model: str = ""
    """Model id (logged per run); empty = the preset's (paper: gpt-4.1-mini, gemini-2.0-flash, Qwen3-VL-8B)."""
    api_key_env: str = ""
    """Environment variable holding the API key (keys are never read from configs); empty = the preset's."""
    timeout_s: Positive = 120.0
    """Per-request timeout in seconds."""
    max_retries: Natural = 6
    """Retries on 429 / 5xx / timeouts / connection errors / malformed bodies (never on other 4xx)."""
    backoff_s: NonNegative = 1.0
    """First retry delay; doubles per retry, with 0-25 % jitter, unless the server says when to retry."""
    max_backoff_s: NonNegative = 60.0
    """Longest single retry delay."""
    concurrency: Count = 8
    """Requests in flight at once."""
    requests_per_minute: NonNegative = 0.0
    """Client-side rate limit (0 = none)."""
    temperature: Annotated[float, Range(0, 2)] = 0.0
    """Sampling temperature."""
    max_tokens: Count = 1500
    """Completion-token cap per request (also the worst case the budget reserves)."""
    price_input_per_mtok: float = -1.0
    """Dollars per million input tokens; negative = the preset's price table."""
    price_output_per_mtok: float = -1.0
    """Dollars per million output tokens; negative = the preset's price table."""
    image_tokens: Natural = 1000
    """Input tokens reserved per image before a request (an upper bound; actual usage is charged after)."""
    budget_usd: NonNegative = 10.0
    """Hard dollar cap for the run: a request that could cross it is not sent (BudgetExceeded)."""
    cache: CacheMode = "use"
    """Query cache: use (read and write), replay (a miss is an error, no requests), off."""
    cache_path: str = ""
    """sqlite file of the query cache; empty = ``query_cache.sqlite`` in the run folder (share one to reuse)."""
    check_images: bool = True
    """Before the first VLM query, check that the backend really sees images (text-only servers ignore them)."""


@dataclass
class TeacherConfig:
    """Where preference labels come from (paper: a VLM; offline: a calibrated simulated VLM or B-Pref's teacher)."""

    teacher: TeacherName = "simulated"
    """Who labels the pairs: simulated, scripted, vlm or human. simulated: the offline VLM stand-in that reads the
    shown frames' visible state; scripted: B-Pref's oracle teacher on the benchmark's dense reward; vlm: a real VLM;
    human: a person on a local page (--human.*)."""
    frames_per_clip: Count = 3
    """Frames of each segment shown to the VLM (paper: 3)."""
    noise_scale: NonNegative = 1.0
    """Simulated VLM: multiplies each task's perception noise on its visible quantity (docs/offline-stand-ins.md;
    calibrated once so that the standard teacher-stats mix lands near the paper's Fig. 5)."""
    threshold_scale: NonNegative = 1.0
    """Simulated VLM: multiplies each task's perceptual threshold, the smallest completion difference between two
    clips it tells apart (below it: no preference)."""
    image_noise_scale: NonNegative = 2.0
    """Simulated VLM at image level (RL-VLM-F's queries, one still frame per image): multiplies the perception
    noise again, on top of noise_scale (a still frame shows no motion; calibrated once, on teacher-stats' rollouts,
    so that its mix lands near the paper's Fig. 5 image level: docs/evidence/teacher-image-calibration.py)."""
    image_threshold_scale: NonNegative = 3.5
    """Simulated VLM at image level: multiplies the perceptual threshold again, on top of threshold_scale
    (calibrated with image_noise_scale)."""
    not_started: Share = 0.05
    """Simulated VLM: "no preference" when neither clip shows a frame past this completion (both look equally
    incomplete, as the paper's prompt asks)."""
    depth_weight: Share = 0.3
    """Simulated VLM: a position offset along the camera's line of sight is perceived at this share of its length
    (one view shows depth poorly; 1 = no such confusion)."""
    confusions: bool = True
    """Simulated VLM: apply each task's systematic confusion (depth, a dial turned the wrong way, a hammer resting
    on the nail)."""
    score_noise: NonNegative = 0.5
    """Simulated VLM: extra noise (in completion) on the per-frame scores it writes, beyond the perception noise
    its decision shares (an absolute score is harder to give than a comparison)."""
    score_step: Annotated[float, Range(0, 1, open_low=True)] = 0.1
    """Simulated VLM: its per-frame completion scores are rounded to this step (VLMs answer 0.3, 0.7, ...)."""
    beta: NonNegative = 0.0
    """Scripted teacher: Bradley-Terry rationality (0 = perfectly rational)."""
    gamma: Share = 1.0
    """Scripted teacher: myopic discount of earlier steps (1 = none)."""
    eps_mistake: Share = 0.0
    """Scripted teacher: probability of flipping a label."""
    eps_skip: NonNegative = 0.0
    """Scripted teacher: skip pairs whose best return is below eps_skip x margin."""
    eps_equal: NonNegative = 0.0
    """Scripted teacher: "no preference" when returns differ by less than eps_equal x margin."""
    provider: ProviderConfig = field(default_factory=ProviderConfig)
    """VLM endpoint for teacher=vlm."""


@dataclass
class FormalConfig:
    """Formal Reward Module (paper section 3.1, reward-learning table)."""

    proposer: ProposerName = "offline"
    """Who writes reward code: offline (no API), offline-generic or llm. Offline reads the task's text as the
    prompt gives it; offline-generic is the earlier stand-in (random programs); llm the provider below."""
    candidates: Count = 4
    """Candidates per search (paper: 4)."""
    searches: Count = 5
    """Searches in all: the task-completion search before training plus searches-1 preference searches."""
    update_every: Count = 25_000
    """M: steps between preference-alignment searches."""
    candidate_fraction: Share = 0.1
    """Each F_c candidate's short training, as a share of the run's steps (0: none). The authors' code:
    ``num_train_steps // 10``, 50k at 500k; with 0 the first valid candidate is kept."""
    candidate_steps: Natural = 0
    """Each F_c candidate's env steps when above 0, in place of candidate_fraction. 19000: corerl before 0.2, which
    read the table's "Initialize Formal Reward Steps" as this; it is the warm-up, ``core.warmup_steps``."""
    candidate_score: CandidateScore = "train"
    """What scores an F_c candidate: its training or its final evaluation. train: the mean task success over all of
    its training episodes (the authors' code); eval: its evaluation success over ``init_eval_episodes`` at its end
    (corerl before 0.2). Ties go to the candidate proposed first."""
    init_eval_episodes: Count = 3
    """Evaluation episodes at the end of each F_c candidate's training (its score when candidate_score is eval)."""
    candidate_seeds: CandidateSeeds = "own"
    """How the F_c candidates' trainings are seeded. own: candidate i with the run's seed x 1000 + i (corerl), so
    each has its own random-action phase, and a success there (before any update, whatever its program) counts in
    its score only; shared: every candidate with the run's seed x 1000 (common random numbers: the same random
    phase, the same start states, so only the programs differ). The authors' code trains every candidate with seed 0
    whatever the run's seed (``config/frm_iter.yaml``)."""
    initial_programs: str = ""
    """Reward programs a user hands in: comma-separated ``.py`` files. The F_c search chooses among them instead of
    asking the proposer (one file: used as it is, no training), as the authors' saved per-task programs; refinement
    then goes on as configured. They pass the same validator and sandbox, and are copied into the run folder
    (``formal/initial/``)."""
    fp_rule: FpRule = "paper"
    """How F_p counts labels: paper (eq. 3) or code (the authors'). paper: every label; a no-preference label earns
    0.5 for any strict ordering, a tie earns nothing. code: accuracy over the strict labels only, a tie counted as
    preferring the first segment."""
    refine_until: Natural = 100_000
    """Preference searches run every M steps up to this step (0: to the end). The authors'
    ``FRM_align_max_steps``. A candidate replaces the incumbent only when its F_p is strictly higher."""
    feedback_episodes: Count = 10
    """Recent training episodes the policy-feedback statistics cover."""
    clip: Positive = 1.0
    """The formal reward program's range [-clip, clip]. The prompts ask for a total within it (the paper's prompt:
    [-1, 1]), the offline proposer writes within it, and the output is clipped to it (``core.fusion`` scales it
    after)."""
    cpu_s: Positive = 20.0
    """Sandbox CPU seconds per reward-program call."""
    memory_mb: Annotated[int, Range(64)] = 2048
    """Sandbox address-space cap per reward-program worker."""
    provider: ProviderConfig = field(default_factory=ProviderConfig)
    """LLM endpoint for proposer=llm."""


@dataclass
class ResidualConfig:
    """Residual Reward Module (paper section 3.2, reward-learning table)."""

    query_every: Count = 4_000
    """N: steps between query sessions (each followed by reward learning and a relabel)."""
    queries_per_session: Count = 20
    """H: segment pairs per session."""
    max_feedback: Natural = 500
    """Labels in all; querying stops there."""
    segment: Count = 20
    """Segment length in steps."""
    members: Count = 3
    """Reward models in the ensemble."""
    architecture: Architecture = "cnn"
    """cnn (RL-VLM-F's 4-layer CNN, MetaWorld), resnet18 (deformable tasks) or mlp (PEBBLE's state-action MLP)."""
    kl_weight: NonNegative = 5.0
    """alpha: weight of the importance-weight KL term (0 = rrm-no-imp)."""
    importance_temperature: Positive = 1.0
    """tau: the temperature of the importance-weight softmaxes (1 = the paper). The teacher's per-frame scores are
    divided by tau before their softmax, and the member's per-frame rewards R by the same tau before theirs, so that
    the KL term can shape rewards within a segment. Applied when training; stored labels keep their tau = 1 weights
    (a label without scores keeps its weights)."""
    lr: Positive = 3e-4
    """Adam learning rate."""
    batch_size: Count = 32
    """Pairs per member per gradient step (8 for the ResNet)."""
    max_epochs: Count = 10
    """Epochs over the labels per session at most."""
    early_stop_accuracy: Share = 0.97
    """Stop a session's training once every member reaches this training accuracy (PEBBLE)."""
    augment_shift: Natural = 0
    """Random shift (DrQ) of each training frame by up to this many pixels, edges repeated (0 = the paper)."""
    weight_decay: NonNegative = 0.0
    """AdamW's decoupled weight decay of the reward models (0 = Adam, the paper)."""
    label_smoothing: Share = 0.0
    """eps: the CE's preference target is (1 - eps) y + eps / 2 (0 = the paper; ratings ignore it)."""
    clip: Positive = 1.0
    """The residual reward's bound: the ensemble's mean tanh output is clipped to [-clip, clip] (1: no clip). The
    clipped value is what ``core.fusion`` scales."""


@dataclass
class PretrainConfig:
    """PEBBLE's unsupervised pre-training (used by CLIP Score, RL-VLM-F, PrefVLM and ERL-VLM, as in the paper)."""

    unsup_steps: Natural = 9_000
    """Steps after the random steps during which SAC maximises the k-NN state-entropy reward (MetaWorld: 9000)."""
    knn_k: Count = 5
    """k of the k-NN state-entropy estimate (PEBBLE: 5)."""
    normalize: bool = True
    """Divide the entropy reward by its running standard deviation (PEBBLE does)."""
    reset_update: Natural = 100
    """Gradient steps on the learned reward right after the critic is reset at the end of pre-training."""


@dataclass
class RatingConfig:
    """ERL-VLM's rating-based reward learning (absolute ratings of single frames)."""

    classes: RatingClasses = 2
    """Rating classes: 2 (bad, good; ERL-VLM's MetaWorld setting) or 3 (bad, average, good)."""
    loss: RatingLoss = "mae"
    """mae (ERL-VLM's default) or ce over the class probabilities."""
    temperature: Positive = 30.0
    """Sharpness k of the class logits -k (r - lower)(r - upper)."""
    class_weights: bool = True
    """Weight each rating by its class's inverse frequency."""
    stratified: bool = True
    """Minibatches keep the label set's class shares."""
    noise: NonNegative = 0.15
    """Offline rater: standard deviation of the noise added to the rated frame's visible completion before it is
    binned into a rating."""


@dataclass
class SimilarityConfig:
    """PrefVLM's labeler: a VLM's image-text similarity summed over each segment, then RIME noise filtering."""

    scorer: ScorerName = "simulated"
    """simulated (offline stand-in from each frame's visible completion, never true progress) or checkpoint (a local
    embedding model, see ``checkpoint``)."""
    checkpoint: str = ""
    """Local folder of a CLIP-style model (transformers or open_clip layout) for scorer=checkpoint (paper: LIV)."""
    score_spearman: Correlation = 0.3
    """Simulated scorer: Spearman rho of the per-frame similarity with the frame's visible completion (the task's
    visible quantity, :mod:`corerl.tasks.visible`), where that is spread evenly over [0, 1]."""
    rime_alpha: NonNegative = 0.5
    """RIME: weight of the running max KL in the trust threshold -ln(x) + alpha x."""
    rime_beta_init: NonNegative = 3.0
    """RIME: initial weight of the KL variance term of the threshold."""
    rime_beta_min: NonNegative = 1.0
    """RIME: final weight of the KL variance term."""
    rime_decay_updates: Count = 30
    """RIME: reward updates over which beta falls linearly from its initial to its final value."""
    rime_flip_tau: Annotated[float, Range(0, 1, open_low=True, open_high=True)] = 0.001
    """RIME: labels whose KL exceeds -ln(tau) are flipped for training."""
    human_finetune: bool = False
    """PrefVLM's human relabelling and VLM fine-tuning of the filtered labels (needs a person; not implemented)."""


@dataclass
class CodegenConfig:
    """Eureka and Text2Reward: reward code chosen by short policy trainings, refined over the FRM's searches."""

    candidate_steps: Count = 4_750
    """Env steps of the short SAC training that scores each candidate (task completion, F_c); the paper gives no
    value: 19,000 / 4, the reward-learning table's "Initialize Formal Reward Steps" (corerl 0.1 read it as each F_c
    candidate's training; since 0.2 it is CoRe's formal-only warm-up) split over one search's 4 candidates (5 searches
    of 4 at 19,000 each would add 380k steps)."""
    feedback: CodegenFeedback = "critique"
    """Text2Reward's feedback between rounds: critique (offline, written from success and progress statistics) or
    human (the terminal shows the rollout video's path and reads the feedback text)."""
    clip: Positive = 1.0
    """The generated reward is clipped to [-clip, clip] (a program's output is clipped, never rejected for its
    range)."""


@dataclass
class ClipScoreConfig:
    """CLIP Score (Rocamonde et al.): reward = similarity of the current frame's and the task text's embeddings."""

    checkpoint: str = ""
    """Local folder of a CLIP model in the transformers layout (no weights can be downloaded)."""
    baseline_weight: Share = 0.0
    """Goal-baseline regularisation alpha in [0, 1] (0 = plain cosine similarity)."""
    baseline_text: str = "a robot arm on a table"
    """The baseline prompt b of the regularisation (the direction g - b is kept with weight alpha)."""
    image_size: Count = 224
    """Side of the frames rendered for the CLIP image encoder."""


@dataclass
class HumanConfig:
    """A person as the teacher (``--teacher human``): the local labeling page each query session serves."""

    host: str = "127.0.0.1"
    """Address of the page (127.0.0.1: this machine only; any other is still behind the run's token)."""
    port: Port = 0
    """Port of the page (0: a free one, printed)."""
    timeout: NonNegative = 0.0
    """Seconds a query session waits for its answers (0: as long as it takes)."""
    on_timeout: OnTimeout = "pause"
    """After a timeout: skip the unanswered pairs, or pause (exit code 3, answers kept; --resume asks the rest)."""


@dataclass
class SceneConfig:
    """How a task's episodes start (MetaWorld tasks; the deformable tasks have one start)."""

    start: StartState = "near"
    """near (the paper's start state: the gripper starts a few cm from the task's object, see ``corerl tasks``;
    a task outside the paper's has none and starts as metaworld) or metaworld (MetaWorld's own hand position)."""
    disturbance: bool = False
    """The paper's visual disturbance (MetaWorld tasks). A red cube moves randomly through every rendered frame
    (VLM queries, reward-model frames, videos); drawn only, so physics and state observations are unchanged."""


@dataclass
class CoreConfig:
    """How CoRe combines its two rewards over the run (the paper leaves it open; the authors' code decides)."""

    fusion: Fusion = "scale"
    """How the two rewards are summed: scale (the authors' code) or clip (corerl before 0.2). scale: SAC trains on
    (1 - alpha) * FR + alpha * RR, FR the program clipped to +-frm.clip and RR the ensemble's tanh output, with
    alpha = 0 during the warm-up, so each term lands in [-0.5, 0.5]. clip: each reward clipped to +-term_clip and
    summed, the prompts asking for that range. The weights apply to every stored row alike, old and new."""
    alpha: Share = 0.5
    """alpha of scale: the residual reward's weight after the warm-up (the authors' ``reward_alpha``)."""
    term_clip: Positive = 0.5
    """clip: each reward is clipped to [-term_clip, term_clip] (the paper's "clipped to [-0.5, 0.5]")."""
    warmup_steps: Natural = 19_000
    """Formal-only warm-up after the random steps (0: the first session at N, corerl before 0.2). The table's
    "Initialize Formal Reward Steps", the authors' ``num_pre_steps``: the residual reward's first query session runs
    at random_steps + warmup_steps, then every N."""
    reset_update: Natural = 100
    """Critic updates after the reset that ends the warm-up (0: no reset). The critics are re-initialised and
    updated this many times on the combined reward (the authors' ``reset_update``, PEBBLE's reset)."""


@dataclass
class LogConfig:
    """Where a run's scalars go besides ``metrics.csv`` (TensorBoard: ``--tensorboard``)."""

    wandb: bool = False
    """Also send TensorBoard's scalars (train/, eval/, reward/, feedback/, timing/) and the config to Weights & Biases
    (the ``wandb`` extra)."""
    wandb_project: str = "corerl"
    """W&B project of the run."""
    wandb_entity: str = ""
    """W&B entity (user or team); empty = the account's default."""
    wandb_mode: WandbMode = "auto"
    """online; offline (no account or network: files in the run's ``wandb/`` for ``wandb sync``); auto (WANDB_MODE,
    else online)."""


def _baseline_rrm(**changes: Any) -> Any:
    return field(default_factory=lambda: ResidualConfig(**changes))


@dataclass
class TrainConfig:
    """The training loop (Algorithm 1's outer loop) and run bookkeeping."""

    task: str = "metaworld/drawer-open"
    """Task name (see ``corerl tasks``, ``--all``: every MetaWorld v3 task)."""
    task_description: Annotated[str, Pattern(r"[^\n\r]*", "one line")] = ""
    """Task description the reward writer and clip-score read instead of the task's own; needed outside the
    paper's tasks."""
    method: str = "env-dense"
    """Method name (see ``corerl methods``)."""
    steps: Count = 500_000
    """Environment steps to train for (one SAC update per step after the random steps)."""
    seed: Seed = 0
    """Run seed; every random generator of the run is derived from it."""
    random_steps: Natural = 1_000
    """Initial steps with uniformly random actions and no updates."""
    eval_every: Count = 10_000
    """Steps between evaluations (an evaluation also runs at the last step)."""
    eval_episodes: Count = 10
    """Episodes per evaluation, deterministic policy, on a separately seeded environment."""
    checkpoint_every: Count = 25_000
    """Steps between checkpoints (rounded up to an episode end; one is also written at the end)."""
    reward_batch: Count = 50
    """New transitions whose formal/residual rewards are computed together (sandbox and CNN calls are batched);
    SAC never samples a transition before its rewards are in."""
    buffer_capacity: Count = 1_000_000
    """Replay-buffer capacity in transitions (the ring buffer wraps beyond it)."""
    frame_size: Annotated[int, Range(8)] = 48
    """Side in pixels of the per-step frames stored for image reward models (used only by methods that need them).
    48 keeps a 500k-step run's frames at 3.5 GB (RL-VLM-F: 300 px, 54 GB at its 200k cap)."""
    video: bool = True
    """Write an mp4 of the final policy into the run folder."""
    video_size: Annotated[int, Range(16)] = 320
    """Side in pixels of the video frames."""
    tensorboard: bool = True
    """Also log to TensorBoard (``tb/`` in the run folder)."""
    torch_threads: Count = 2
    """torch CPU threads for the SAC update (the machine's core count is a good start)."""
    retain_freed_memory: bool = True
    """Keep freed memory in the process for reuse (glibc): the reward model's large batches then stop page-faulting
    afresh each time (:func:`corerl.machine.retain_freed_memory`). It applies to the whole process, for its life, and
    keeps its resident size at the peak; ``--no-retain-freed-memory`` leaves the allocator as it was."""
    device: Device = "cpu"
    """torch device for networks and replay buffer (``cpu`` or ``cuda``)."""
    progress_bar: bool = True
    """Show a progress bar with steps/s, ETA and the latest success rate."""
    scene: SceneConfig = field(default_factory=SceneConfig)
    """How episodes start."""
    sac: SACConfig = field(default_factory=SACConfig)
    """SAC settings."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    """Preference labels (methods that query)."""
    human: HumanConfig = field(default_factory=HumanConfig)
    """The labeling page of ``--teacher human``."""
    core: CoreConfig = field(default_factory=CoreConfig)
    """CoRe's reward fusion and warm-up (core; frm takes its label schedule)."""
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
    log: LogConfig = field(default_factory=LogConfig)
    """Logging besides metrics.csv and TensorBoard."""
