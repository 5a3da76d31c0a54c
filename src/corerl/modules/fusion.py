"""CoRe's reward fusion over the run: the formal-only warm-up, then the residual reward's weight and a critic reset.

The paper sums the two rewards, each "clipped to [-0.5, 0.5]"; the authors' code trains on (1 - alpha) * FR +
alpha * RR with FR the program clipped to [-1, 1], RR the ensemble's tanh output, alpha = 0 for the
``warmup_steps`` after the random steps and 0.5 after them, and at the switch resets the critic and updates it
``reset_update`` times (PEBBLE's reset). Here the weights live in the trainer's sampler, so every stored row is
trained under the current alpha: the intended sum, without the authors' buffer storing some rows already scaled.
"""

from __future__ import annotations

from corerl.interface import BeforeTraining, Event, Once, RewardModule, RunContext


def warmup_end(config) -> int | None:
    """The step a run's formal-only warm-up ends (random steps + ``core.warmup_steps``; None without a warm-up)."""
    return config.random_steps + config.core.warmup_steps if config.core.warmup_steps > 0 else None


class RewardFusion(RewardModule):
    """Sets the weights of ``formal`` and ``residual`` in SAC's reward, and resets the critic when the warm-up ends.

    Its events run after the residual module's (method order), so the first query session, the residual reward's
    training and its relabel come first at the switch step.

    Args:
        ctx: The module's context (``ctx.config`` is a ``CoreConfig``).
        switch: The step the warm-up ends (:func:`warmup_end`; None: the final weights from the start).
        residual: Whether the method has a residual reward (False: ``frm-fused``, the formal reward alone on the
            same weights and reset, as CoRe with its residual reward removed).
    """

    name = "fusion"

    def __init__(self, ctx: RunContext, switch: int | None, residual: bool = True) -> None:
        self.ctx, self.cfg, self.switch, self.residual = ctx, ctx.config, switch, residual
        self.switched = False

    def weights(self) -> dict[str, float]:
        """The weights after the warm-up: (1 - alpha, alpha) for ``scale``, (1, 1) for ``clip``."""
        if self.cfg.fusion == "scale":
            weights = {"formal": 1.0 - self.cfg.alpha, "residual": self.cfg.alpha}
        else:
            weights = {"formal": 1.0, "residual": 1.0}
        return weights if self.residual else {"formal": weights["formal"]}

    def schedule(self) -> list[Event]:
        """The starting weights before training; the switch when the warm-up ends (if there is one)."""
        return [BeforeTraining()] + ([Once(self.switch)] if self.switch is not None else [])

    def on_event(self, event: Event) -> dict[str, float]:
        if isinstance(event, BeforeTraining):  # the formal reward alone until the switch
            start = {"formal": 1.0, "residual": 0.0} if self.residual else {"formal": 1.0}
            self.ctx.set_reward_weights(start if self.switch else self.weights())
            return {}
        weights = self.weights()
        self.ctx.set_reward_weights(weights)
        if self.cfg.reset_update > 0:
            self.ctx.request_critic_reset(self.cfg.reset_update)
        self.switched = True
        return {f"{name}_weight": weight for name, weight in weights.items()}

    def state_dict(self) -> dict:
        return {"switched": self.switched}

    def load_state_dict(self, state: dict) -> None:
        self.switched = state["switched"]

    def summary(self) -> dict:
        return {"fusion": self.cfg.fusion, "warmup_end": self.switch, "warmup_switched": self.switched}
