"""CoRe (paper Algorithm 1) and its ablations: formal reward + residual reward, or either alone."""

from corerl.methods.base import Method


def _residual(setup, **kwargs):
    from corerl.modules import ResidualRewardModule

    images = 2 * setup.config.teacher.frames_per_clip
    return ResidualRewardModule(setup.context("residual", setup.config.rrm), setup.teacher("video"), images, **kwargs)


def _term_clip(cfg):
    """CoRe's clip of each reward: ``core.term_clip`` when the fusion is ``clip``, else None (frm.clip, rrm.clip)."""
    return cfg.core.term_clip if cfg.core.fusion == "clip" else None


def _core(setup):
    from corerl.modules import FormalRewardModule, RewardFusion
    from corerl.modules.fusion import warmup_end

    cfg = setup.config
    clip = _term_clip(cfg)
    switch = warmup_end(cfg)
    return [
        FormalRewardModule(setup.context("formal", cfg.frm), clip=clip),
        _residual(setup, clip=clip, first_query=switch),
        RewardFusion(setup.context("fusion", cfg.core), switch),
    ]


def _frm(setup, clip=None):
    from corerl.modules import FormalRewardModule
    from corerl.modules.fusion import warmup_end

    cfg = setup.config
    formal = FormalRewardModule(setup.context("formal", cfg.frm), clip=clip, refinements=cfg.frm.searches - 1)
    if formal.refinements <= 0:
        return [formal]
    # labels for F_p only, on CoRe's query schedule; no residual reward
    return [formal, _residual(setup, train=False, first_query=warmup_end(setup.config))]


def _frm_fused(setup):
    from corerl.modules import RewardFusion
    from corerl.modules.fusion import warmup_end

    cfg = setup.config
    return _frm(setup, _term_clip(cfg)) + [RewardFusion(setup.context("fusion", cfg.core), warmup_end(cfg), False)]


def _rrm(kl_weight):
    def build(setup):
        return [_residual(setup, kl_weight=kl_weight)]  # clipped at rrm.clip (1: no clip) like CoRe's residual

    return build


CORE = Method(
    name="core",
    paper_row="CoRe",
    description="formal reward (LLM code, chosen by preference alignment) + residual image reward from VLM video "
    "preferences with importance weights: (1 - alpha) FR + alpha RR after a formal-only warm-up (--core.*)",
    reward_weights={"formal": 1.0, "residual": 0.0},  # the warm-up's; RewardFusion sets them over the run
    needs_frames=True,
    build=_core,
)

FRM = Method(
    name="frm",
    paper_row="FRM",
    description="formal reward only (ablation); --frm-iterations 0/2/4 gives the paper's FRM^0/FRM^2/FRM^4",
    reward_weights={"formal": 1.0},
    needs_frames=True,
    build=_frm,
)

FRM_FUSED = Method(
    name="frm-fused",
    paper_row="FRM (CoRe's fusion)",
    description="formal reward only on CoRe's schedule: weight 1 in the warm-up, 1 - alpha after it, the critic "
    "reset at the switch (CoRe with its residual reward removed: tells the residual's effect from the switch's)",
    reward_weights={"formal": 1.0},
    needs_frames=True,
    build=_frm_fused,
)

RRM = Method(
    name="rrm",
    paper_row="RRM",
    description="residual image reward only (ablation), importance-weight KL on",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build=_rrm(None),
)

RRM_NO_IMP = Method(
    name="rrm-no-imp",
    paper_row="RRM w/o imp",
    description="residual image reward only, without the importance-weight KL (alpha = 0)",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build=_rrm(0.0),
)
