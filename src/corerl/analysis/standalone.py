"""The FRM and RRM on their own, on rollouts of the scripted expert mixed with random actions.

``corerl frm`` shows Reward-Preference Alignment at work (F_p of every candidate per search); ``corerl rrm`` learns
a residual reward from labelled pairs and reports its Spearman rho with true progress along held-out expert
trajectories (the paper's Fig. 6 measurement).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from corerl.config import FormalConfig, HumanConfig, ResidualConfig, TeacherConfig
from corerl.errors import ConfigError
from corerl.feedback.baseline_teachers import image_teacher
from corerl.feedback.teachers import make_teacher
from corerl.interface import BufferView
from corerl.preferences import PreferenceStore
from corerl.rollouts import collect
from corerl.segments import UniformSampler
from corerl.tasks import make_task, task_spec
from corerl.truth import GroundTruth, with_truth


def label_rollout_pairs(
    task: str,
    teacher_config: TeacherConfig,
    pairs: int,
    episodes: int,
    segment: int,
    seed: int,
    frame_size: int | None = None,
    out: Path | None = None,
    batch: int = 20,
    human: HumanConfig | None = None,
    level: str = "video",
):
    """Rollouts, ``pairs`` uniformly sampled segment pairs and the teacher's answer to each (None = failed).

    Returns ``(buffer, teacher, pairs, labels)``; the pairs are asked ``batch`` at a time, like query sessions
    (``human``: the labeling page's settings for ``--teacher human``). ``level`` ``image`` asks RL-VLM-F's labeler
    (one frame per image) instead of CoRe's video-level one. With ``out``, the answered pairs are also stored in
    ``out/preferences.sqlite`` (what ``corerl agreement`` compares).
    """
    if level not in ("video", "image"):
        raise ConfigError(f"unknown query level {level!r}; valid levels: video, image")
    renders = teacher_config.teacher in ("vlm", "human")
    buffer = collect(task, episodes, seed, frame_size=frame_size, sim_states=renders)
    truth = GroundTruth(buffer)
    instance = make_task(task, seed) if renders else None
    if level == "image":
        teacher = image_teacher(teacher_config, seed, instance, out, task_name=task, human=human)
    else:
        teacher = make_teacher(teacher_config, seed, instance, out, task_name=task, human=human)
    teacher = with_truth(teacher, truth)
    sampled = UniformSampler(segment, np.random.default_rng(seed + 1)).sample(BufferView(buffer), pairs)
    sampled = [truth.pair(p) for p in sampled]  # the analyses compare answers with true progress
    labels = []
    store = None if out is None else PreferenceStore(Path(out) / "preferences.sqlite")
    for k in range(0, len(sampled), batch):
        answers = teacher.label(sampled[k : k + batch])
        labels += answers
        for pair, label in zip(sampled[k : k + batch], answers, strict=True):
            if store is not None and label is not None and pair.query_id not in store:
                store.add(pair, label)
    return buffer, teacher, sampled, labels


def labelled_pairs(
    task: str,
    teacher_config: TeacherConfig,
    labels: int,
    episodes: int,
    segment: int,
    seed: int,
    frame_size: int | None = None,
    out: Path | None = None,
    batch: int = 20,
):
    """:func:`label_rollout_pairs` with failed queries dropped: ``(buffer, teacher, [(pair, label), ...])``."""
    buffer, teacher, pairs, answers = label_rollout_pairs(
        task, teacher_config, labels, episodes, segment, seed, frame_size, out, batch
    )
    return buffer, teacher, [(p, lab) for p, lab in zip(pairs, answers, strict=True) if lab is not None]


def run_frm(
    task: str,
    proposer: str,
    labels: int,
    iterations: int,
    candidates: int,
    seed: int,
    teacher_config: TeacherConfig,
    formal_config: FormalConfig,
    episodes: int = 20,
    out: Path | None = None,
    description: str = "",
) -> list[dict]:
    """Preference searches on a fixed labelled set; returns one record per iteration (candidates and best).

    ``description`` (one line) replaces the task's own description in what the proposer reads (a MetaWorld task
    outside the paper's seven needs it).
    """
    from corerl.feedback.client import ChatClient
    from corerl.rewards.formal import FormalRewardSearch, fp_scorer, policy_feedback
    from corerl.rewards.offline_writer import offline_proposer
    from corerl.rewards.program import component_names
    from corerl.rewards.proposers import LLMProposer

    spec = task_spec(task, description)
    buffer, _, items = labelled_pairs(task, teacher_config, labels, episodes, 20, seed, out=out)
    if proposer == "llm":
        out_dir = Path(out or ".")
        client = ChatClient(formal_config.provider, out_dir / "query_cache.sqlite", out_dir / "frm_requests.jsonl")
        writer = LLMProposer(client, clip=formal_config.clip)
    else:
        writer = offline_proposer(proposer, seed, formal_config.clip)
    search = FormalRewardSearch(spec, writer, candidates, None if out is None else Path(out) / "formal")
    score = fp_scorer(spec, items, formal_config.fp_rule)
    obs = buffer.next_obs[: buffer.size].numpy()
    act = buffer.action[: buffer.size].numpy()
    success = float(np.mean(buffer.progress[: buffer.size] >= 1.0))
    feedback, records = None, []
    for iteration in range(iterations):
        best = search.search(score, feedback)
        records.append(
            {
                "iteration": iteration,
                "candidates": [
                    (c.id, c.status, c.fp, c.reason, component_names(c.source))
                    for c in search.history
                    if c.iteration == iteration
                ],
                "best": best.id,
                "best_fp": best.fp,
            }
        )
        feedback = policy_feedback(search.best_program, spec, obs, act, success, episodes, search.failures())
    records.append({"best_source": search.best.source, "labels": len(items)})
    return records


def run_rrm(
    task: str,
    labels: int,
    kl_weights: list[float],
    seed: int,
    teacher_config: TeacherConfig,
    residual_config: ResidualConfig,
    frame_size: int,
    episodes: int = 20,
    test_episodes: int = 10,
    out: Path | None = None,
    temperatures: list[float] | None = None,
    model_seed: int | None = None,
) -> dict:
    """Learn a residual reward per (``kl_weight``, tau) on the same labels; Spearman rho along expert trajectories.

    The labels arrive in sessions of ``residual_config.queries_per_session`` and the model trains after each on all
    labels so far (``max_epochs`` epochs at most), as in a training run, so that a 500-label measurement has the
    training a 500-label run gives its reward model. ``queries_per_session = 0`` trains once on all labels.
    ``temperatures`` are importance temperatures tau (None = ``residual_config.importance_temperature``); the
    results are in ``result["rho"][(kl_weight, tau)]``. ``model_seed`` (None = ``seed``) seeds the reward models'
    initialisation and minibatch order alone: the rollouts, labels and held-out trajectories stay those of ``seed``,
    so that a few model seeds on one seed's labels separate the training's own spread from the labels'.
    """
    from corerl.analysis.reward_quality import reward_progress_spearman
    from corerl.rewards.residual import ResidualRewardModel

    _, _, items = labelled_pairs(task, teacher_config, labels, episodes, residual_config.segment, seed, frame_size, out)
    test = collect(task, test_episodes, seed + 1000, frame_size=frame_size, expert_share=(1.0, 1.0))
    from corerl.analysis.reward_quality import expert_trajectories

    results = {
        "labels": len(items),
        "comparable": sum(p.comparable for _, p in items),
        "rho": {},
        "test_trajectories": len(expert_trajectories(test)),
    }
    if temperatures is None:
        temperatures = [residual_config.importance_temperature]
    cache = None if out is None else Path(out) / "rrm_results.jsonl"
    key = [task, asdict(teacher_config), asdict(residual_config), frame_size, episodes, test_episodes, seed, len(items)]
    if model_seed is not None:  # appended only when given: the results of earlier studies keep their key
        key.append({"model_seed": model_seed})
    setting = json.dumps(key, sort_keys=True, default=str)
    done = _cached_rrm(cache, setting)
    for kl, tau in ((kl, tau) for kl in kl_weights for tau in temperatures):
        if kl == 0 and (0.0, temperatures[0]) in results["rho"]:
            # without the KL term tau changes nothing (the CE does not see it): the same training, not redone
            results["rho"][(kl, tau)] = results["rho"][(0.0, temperatures[0])]
            continue
        if (float(kl), float(tau)) in done:
            results["rho"][(kl, tau)] = done[(float(kl), float(tau))]
            continue
        model = ResidualRewardModel(
            residual_config.members,
            frame_size,
            residual_config.architecture,
            kl,
            residual_config.lr,
            residual_config.batch_size,
            residual_config.max_epochs,
            residual_config.early_stop_accuracy,
            "cpu",
            seed if model_seed is None else model_seed,
            importance_temperature=tau,
            augment_shift=residual_config.augment_shift,
            weight_decay=residual_config.weight_decay,
            label_smoothing=residual_config.label_smoothing,
        )
        session = residual_config.queries_per_session or max(len(items), 1)
        stats = {"pairs": 0}
        for upto in range(session, len(items) + session, session):
            stats = model.train(items[:upto])
        stats["sessions"] = model.updates
        rho = reward_progress_spearman(lambda idx, m=model: m.reward(test.frames[idx]).numpy(), test)
        results["rho"][(kl, tau)] = {"spearman": rho, **stats}
        if cache is not None:  # a killed study continues from here (the labels are the same for a seed)
            cache.parent.mkdir(parents=True, exist_ok=True)
            with cache.open("a+b") as f:  # opened at its end
                if f.tell() and f.seek(-1, 2) >= 0 and f.read(1) != b"\n":
                    f.write(b"\n")  # a study killed mid-write: its partial line stays one of its own (skipped)
                record = {"setting": setting, "alpha": float(kl), "tau": float(tau)}
                f.write((json.dumps(record | {"result": results["rho"][(kl, tau)]}, default=float) + "\n").encode())
    return results


def _cached_rrm(cache: Path | None, setting: str) -> dict:
    """Results of (alpha, tau) already measured in ``cache`` (JSON lines) with exactly this ``setting`` (task,
    teacher and residual configs, sizes, seed, labels); a line a killed study left unfinished is skipped."""
    if cache is None or not cache.exists():
        return {}
    out = {}
    for line in cache.read_text().splitlines():
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            continue
        if record["setting"] == setting:
            out[(record["alpha"], record["tau"])] = record["result"]
    return out


def run_rrm_grid(
    task: str,
    labels: int,
    kl_weights: list[float],
    temperatures: list[float],
    seeds: list[int],
    teacher_config: TeacherConfig,
    residual_config: ResidualConfig,
    frame_size: int,
    episodes: int = 20,
    test_episodes: int = 10,
    out: Path | None = None,
    model_seed: int | None = None,
) -> dict:
    """:func:`run_rrm` per seed (its own rollouts, labels and held-out trajectories), aggregated per (alpha, tau).
    ``model_seed`` (one seed only) seeds the reward models apart from the labels, as in :func:`run_rrm`.

    Returns ``{"rows": [{"alpha", "tau", "rho_mean", "rho_std", "n", "accuracy_mean", "accuracy_std", "rhos"}],
    one row per alpha > 0 and tau, and one for alpha = 0 (its ``tau`` None: without the KL term tau changes nothing);
    "labels": [per seed], "comparable": [per seed], "test_trajectories": [per seed]}``; the std is over seeds
    (``np.std``, as ``corerl report``).
    """
    per_seed = [
        run_rrm(
            task,
            labels,
            kl_weights,
            seed,
            teacher_config,
            residual_config,
            frame_size,
            episodes,
            test_episodes,
            out,
            temperatures=temperatures,
            model_seed=model_seed,
        )
        for seed in seeds
    ]
    rows = []
    for kl, tau in ((kl, tau) for kl in kl_weights for tau in temperatures):
        if kl == 0 and tau != temperatures[0]:
            continue  # without the KL term tau changes nothing: one row, its tau None
        rhos = np.array([r["rho"][(kl, tau)]["spearman"] for r in per_seed], dtype=np.float64)
        accs = np.array([r["rho"][(kl, tau)].get("accuracy", np.nan) for r in per_seed], dtype=np.float64)
        rows.append(
            {
                "alpha": kl,
                "tau": None if kl == 0 else tau,
                "rho_mean": float(np.mean(rhos)),
                "rho_std": float(np.std(rhos)),
                "n": len(rhos),
                "accuracy_mean": float(np.mean(accs)),
                "accuracy_std": float(np.std(accs)),
                "rhos": rhos.tolist(),
            }
        )
    return {
        "rows": rows,
        "labels": [r["labels"] for r in per_seed],
        "comparable": [r["comparable"] for r in per_seed],
        "test_trajectories": [r["test_trajectories"] for r in per_seed],
    }


def rrm_grid_table(rows: list[dict]) -> str:
    """Markdown table of :func:`run_rrm_grid`'s rows: alpha, tau ("-" at alpha 0), rho mean +- std over seeds and per
    seed, n, train accuracy."""
    lines = ["| α | τ | ρ (mean ± std) | ρ per seed | n | train accuracy |", "|---|---|---|---|---|---|"]
    for r in rows:
        tau = "-" if r["tau"] is None else f"{r['tau']:g}"
        per_seed = ", ".join(f"{x:.3f}" for x in r["rhos"])
        lines.append(
            f"| {r['alpha']:g} | {tau} | {r['rho_mean']:.3f} ± {r['rho_std']:.3f} | {per_seed} | {r['n']} "
            f"| {r['accuracy_mean']:.3f} ± {r['accuracy_std']:.3f} |"
        )
    return "\n".join(lines)
