"""Text2Reward (Xie et al. 2024): reward code from a Pythonic environment abstraction, refined from feedback text."""

from corerl.methods.base import Method


def _build(trainer):
    from corerl.modules import FormalRewardModule
    from corerl.rewards.text_feedback import critique_reflection, human_reflection

    cfg = trainer.config
    FormalRewardModule(
        trainer,
        refinements=0,
        style="text2reward",
        fc_iterations=cfg.frm.searches,
        candidate_steps=cfg.codegen.candidate_steps,
        reflection=human_reflection if cfg.codegen.feedback == "human" else critique_reflection,
        clip=cfg.codegen.clip,
    )
    return []


TEXT2REWARD = Method(
    name="text2reward",
    paper_row="Text2Reward",
    description="LLM reward code from a Pythonic environment abstraction, refined over 5 rounds from feedback "
    "text (a person at the terminal, or an offline critique)",
    reward_weights={"formal": 1.0},
    build_hooks=_build,
)
