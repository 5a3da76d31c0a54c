"""Env Dense and Env Sparse: SAC on the benchmark's own reward (paper rows "Env Dense", "Env Sparse")."""

from corerl.methods.base import Method

ENV_DENSE = Method(
    name="env-dense",
    paper_row="Env Dense",
    description="SAC on the benchmark's hand-written dense reward (MetaWorld v2 reward, 0..10 per step)",
    reward_weights={"env_dense": 1.0},
)

ENV_SPARSE = Method(
    name="env-sparse",
    paper_row="Env Sparse",
    description="SAC on the benchmark's sparse reward: 1 on a step where the task is solved, else 0",
    reward_weights={"env_sparse": 1.0},
)
