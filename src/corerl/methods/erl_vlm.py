"""ERL-VLM (Luu et al. 2025): PEBBLE pre-training, then an image reward CNN from absolute VLM ratings of frames."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import RatingRewardModule, UnsupervisedPretraining

    cfg = setup.config
    pebble = UnsupervisedPretraining(setup.context("pebble", cfg.pebble))
    ratings = RatingRewardModule(
        setup.context("rating", cfg.erlvlm), cfg.rating, setup.teacher("rating"), pebble.first_query
    )
    return [ratings, pebble]


ERL_VLM = Method(
    name="erl-vlm",
    paper_row="ERL-VLM",
    description="PEBBLE pre-training, then an image reward CNN ensemble from absolute VLM ratings (bad/good) of "
    "single frames with the rating-based loss",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build=_build,
)
