"""RL-VLM-F (Wang et al. 2024): PEBBLE pre-training, then a CNN reward ensemble from image-level VLM preferences."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import ResidualRewardModule, UnsupervisedPretraining

    cfg = setup.config
    pebble = UnsupervisedPretraining(setup.context("pebble", cfg.pebble))
    residual = ResidualRewardModule(
        setup.context("residual", cfg.rlvlmf),
        setup.teacher("image"),
        images_per_query=2,
        first_query=pebble.first_query,
    )
    return [residual, pebble]


RL_VLM_F = Method(
    name="rl-vlm-f",
    paper_row="RL-VLM-F",
    description="PEBBLE pre-training, then an image reward CNN ensemble (Bradley-Terry) from VLM preferences "
    "between two single frames (two-stage prompt)",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build=_build,
)
