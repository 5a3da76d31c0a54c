"""CoRe (paper Algorithm 1) and its ablations: formal reward + residual reward, or either alone."""

from corerl.methods.base import Method


def _core(trainer):
    from corerl.modules import FormalRewardModule, ResidualRewardModule

    formal = FormalRewardModule(trainer)
    residual = ResidualRewardModule(trainer)
    return formal.hooks() + residual.hooks()


def _frm(trainer):
    from corerl.modules import FormalRewardModule, ResidualRewardModule

    formal = FormalRewardModule(trainer, refinements=trainer.config.frm.searches - 1)
    labels = ResidualRewardModule(trainer, train=False)  # labels for F_p only; no residual reward
    return formal.hooks() + (labels.hooks() if formal.refinements > 0 else [])


def _rrm(kl_weight):
    def build(trainer):
        from corerl.modules import ResidualRewardModule

        return ResidualRewardModule(trainer, kl_weight=kl_weight, clip=1.0).hooks()

    return build


CORE = Method(
    name="core",
    paper_row="CoRe",
    description="formal reward (LLM code, chosen by preference alignment) + residual image reward from VLM video "
    "preferences with importance weights; each clipped to +-0.5",
    reward_weights={"formal": 1.0, "residual": 1.0},
    needs_frames=True,
    build_hooks=_core,
)

FRM = Method(
    name="frm",
    paper_row="FRM",
    description="formal reward only (ablation); --frm-iterations 0/2/4 gives the paper's FRM^0/FRM^2/FRM^4",
    reward_weights={"formal": 1.0},
    needs_frames=True,
    build_hooks=_frm,
)

RRM = Method(
    name="rrm",
    paper_row="RRM",
    description="residual image reward only (ablation), importance-weight KL on",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build_hooks=_rrm(None),
)

RRM_NO_IMP = Method(
    name="rrm-no-imp",
    paper_row="RRM w/o imp",
    description="residual image reward only, without the importance-weight KL (alpha = 0)",
    reward_weights={"residual": 1.0},
    needs_frames=True,
    build_hooks=_rrm(0.0),
)
