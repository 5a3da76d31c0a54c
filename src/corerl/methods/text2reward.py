"""Text2Reward (Xie et al. 2024): reward code from a Pythonic environment abstraction, refined from feedback text."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import codegen_reward
    from corerl.rewards.text_feedback import human_reflection

    human = setup.config.codegen.feedback == "human"
    return [codegen_reward(setup, "text2reward", human_reflection if human else setup.critic())]


TEXT2REWARD = Method(
    name="text2reward",
    paper_row="Text2Reward",
    description="LLM reward code from a Pythonic environment abstraction, refined over 5 rounds from feedback "
    "text (a person at the terminal, or an offline critique)",
    reward_weights={"formal": 1.0},
    build=_build,
)
