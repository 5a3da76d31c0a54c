"""PrefVLM (Ghosh et al. 2025): segment preferences from a VLM's image-text similarity, RIME-filtered, state MLP."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import ResidualRewardModule, UnsupervisedPretraining
    from corerl.rewards.rime import RimeFilter

    cfg, sim = setup.config, setup.config.similarity
    pebble = UnsupervisedPretraining(setup.context("pebble", cfg.pebble))
    rime = RimeFilter(sim.rime_alpha, sim.rime_beta_init, sim.rime_beta_min, sim.rime_decay_updates, sim.rime_flip_tau)
    residual = ResidualRewardModule(
        setup.context("residual", cfg.prefvlm),
        setup.teacher("similarity"),
        images_per_query=2 * cfg.prefvlm.segment,
        first_query=pebble.first_query,
        label_filter=rime,
    )
    return [residual, pebble]


PREFVLM = Method(
    name="prefvlm",
    paper_row="PrefVLM",
    description="PEBBLE pre-training, then a state-action reward MLP from segment preferences by summed VLM "
    "image-text similarity (LIV in the paper), with RIME noise filtering",
    reward_weights={"residual": 1.0},
    needs_frames=False,
    needs_sim_states=True,
    build=_build,
)
