"""ERL-VLM (Luu et al. 2025): PEBBLE pre-training, then an image reward CNN from absolute VLM ratings of frames."""

from corerl.methods.base import Method


def _build(trainer):
    from corerl.feedback.baseline_teachers import rating_teacher
    from corerl.modules import RatingRewardModule
    from corerl.pretraining import UnsupervisedPretraining

    cfg = trainer.config
    pebble = UnsupervisedPretraining(trainer)
    task = trainer.render_task if cfg.teacher.teacher == "vlm" else None
    rater = rating_teacher(cfg.teacher, cfg.rating, cfg.seed + 17, task, trainer.run_dir)
    ratings = RatingRewardModule(trainer, rater, pebble.first_query)
    return ratings.hooks() + pebble.hooks()


ERL_VLM = Method(
    name="erl-vlm",
    paper_row="ERL-VLM",
    description="PEBBLE pre-training, then an image reward CNN ensemble from absolute VLM ratings (bad/good) of "
    "single frames with the rating-based loss",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build_hooks=_build,
)
