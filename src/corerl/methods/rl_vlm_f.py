"""RL-VLM-F (Wang et al. 2024): PEBBLE pre-training, then a CNN reward ensemble from image-level VLM preferences."""

from corerl.methods.base import Method


def _build(trainer):
    from corerl.feedback.baseline_teachers import image_teacher
    from corerl.modules import ResidualRewardModule
    from corerl.pretraining import UnsupervisedPretraining

    cfg = trainer.config
    pebble = UnsupervisedPretraining(trainer)
    task = trainer.render_task if cfg.teacher.teacher == "vlm" else None
    labeler = image_teacher(cfg.teacher, cfg.seed + 17, task, trainer.run_dir)
    residual = ResidualRewardModule(trainer, config=cfg.rlvlmf, teacher=(labeler, 2), first_query=pebble.first_query)
    return residual.hooks() + pebble.hooks()


RL_VLM_F = Method(
    name="rl-vlm-f",
    paper_row="RL-VLM-F",
    description="PEBBLE pre-training, then an image reward CNN ensemble (Bradley-Terry) from VLM preferences "
    "between two single frames (two-stage prompt)",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build_hooks=_build,
)
