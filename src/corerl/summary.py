"""A finished run's ``summary.json``: its scores, curve, hours, feedback and cost, and where they came from."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from corerl.trainer import Trainer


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
        "wall_split_s": trainer.timing.split(trainer.wall_s),
        "reward_weights": trainer.reward_weight_map(),
        "critic_resets": len(trainer.critic_reset_steps),
        "critic_reset_steps": trainer.critic_reset_steps,
        "video": str(video.relative_to(trainer.run_dir)) if video else None,
    }
    extra: dict = {}
    for module in trainer.modules.values():
        extra.update(module.summary())
    extra = json.loads(json.dumps(extra, default=float))
    summary.update(extra)
    summary["labels"] = extra.get("labels", 0)
    summary["images_sent"] = extra.get("images_sent", 0)
    summary["tokens"] = extra.get("vlm_tokens", 0) + extra.get("llm_tokens", 0)
    summary["cost_usd"] = round(extra.get("vlm_cost_usd", 0.0) + extra.get("llm_cost_usd", 0.0), 6)
    summary["env_steps_total"] = trainer.step + extra.get("fc_env_steps", 0)  # policy + candidate trainings
    summary["offline_stand_ins"] = [
        name for name, flag in (("teacher", "teacher_offline"), ("proposer", "proposer_offline")) if extra.get(flag)
    ]
    if (trainer.run_dir / "preferences.sqlite").exists():  # the labels against ground truth (paper Fig. 5)
        from corerl.analysis.labels import stored_label_stats

        stats = stored_label_stats(trainer.preferences())
        if stats is not None:  # the store holds labels
            summary["labels_against_truth"] = stats
    first, *resumes = trainer.provenance
    summary["provenance"] = {**first, "resumes": resumes}
    return summary
