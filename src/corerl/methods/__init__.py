"""Method registry: one short module per row of the paper's tables."""

from corerl.errors import ConfigError
from corerl.methods.base import Method, MethodSetup
from corerl.methods.clip_score import CLIP_SCORE
from corerl.methods.core import CORE, FRM, FRM_FUSED, RRM, RRM_NO_IMP
from corerl.methods.env_reward import ENV_DENSE, ENV_SPARSE
from corerl.methods.erl_vlm import ERL_VLM
from corerl.methods.eureka import EUREKA
from corerl.methods.prefvlm import PREFVLM
from corerl.methods.rl_vlm_f import RL_VLM_F
from corerl.methods.text2reward import TEXT2REWARD

_METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        CORE,
        FRM,
        RRM,
        RRM_NO_IMP,
        FRM_FUSED,
        CLIP_SCORE,
        EUREKA,
        TEXT2REWARD,
        RL_VLM_F,
        PREFVLM,
        ERL_VLM,
        ENV_DENSE,
        ENV_SPARSE,
    )
}

__all__ = ["Method", "MethodSetup", "get_method", "method_names"]


def method_names() -> tuple[str, ...]:
    """Names of all registered methods."""
    return tuple(_METHODS)


def get_method(name: str) -> Method:
    """The method called ``name``; :class:`ConfigError` naming the valid methods if unknown."""
    if name not in _METHODS:
        raise ConfigError(f"unknown method {name!r}; valid methods: {', '.join(_METHODS)}")
    return _METHODS[name]
