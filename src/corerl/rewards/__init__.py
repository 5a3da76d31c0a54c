"""Rewards: sandboxed formal reward programs, the formal-reward search, the residual image reward model."""

from corerl.rewards.program import RewardProgram, SandboxLimits, compile_reward_program

__all__ = ["RewardProgram", "SandboxLimits", "compile_reward_program"]
