"""PrefVLM (Ghosh et al. 2025): segment preferences from a VLM's image-text similarity, RIME-filtered, state MLP."""

from corerl.methods.base import Method


def _build(trainer):
    from corerl.feedback.baseline_teachers import similarity_teacher
    from corerl.modules import ResidualRewardModule
    from corerl.pretraining import UnsupervisedPretraining
    from corerl.rewards.rime import RimeFilter

    cfg, sim = trainer.config, trainer.config.similarity
    pebble = UnsupervisedPretraining(trainer)
    task = trainer.render_task if sim.scorer == "checkpoint" else None
    labeler = similarity_teacher(sim, cfg.seed + 17, task)
    rime = RimeFilter(sim.rime_alpha, sim.rime_beta_init, sim.rime_beta_min, sim.rime_decay_updates, sim.rime_flip_tau)
    residual = ResidualRewardModule(
        trainer,
        config=cfg.prefvlm,
        teacher=(labeler, 2 * cfg.prefvlm.segment),
        first_query=pebble.first_query,
        label_filter=rime,
    )
    return residual.hooks() + pebble.hooks()


PREFVLM = Method(
    name="prefvlm",
    paper_row="PrefVLM",
    description="PEBBLE pre-training, then a state-action reward MLP from segment preferences by summed VLM "
    "image-text similarity (LIV in the paper), with RIME noise filtering",
    reward_weights={"residual": 1.0},
    needs_frames=False,
    needs_sim_states=True,
    build_hooks=_build,
)
