"""Eureka (Ma et al. 2023): LLM reward code from the environment's source, chosen by short trainings, reflected on."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import codegen_reward

    return [codegen_reward(setup, "eureka")]


EUREKA = Method(
    name="eureka",
    paper_row="Eureka",
    description="LLM reward code from the task's (pruned) environment source; 5 searches x 4 candidates, each "
    "scored by a short SAC training, with reward reflection on per-component statistics",
    reward_weights={"formal": 1.0},
    build=_build,
)
