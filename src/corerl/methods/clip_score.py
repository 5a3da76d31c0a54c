"""CLIP Score (Rocamonde et al. 2023): PEBBLE pre-training, then reward = CLIP similarity of frame and task text."""

from corerl.methods.base import Method


def _build(setup):
    from corerl.modules import ClipScoreModule, UnsupervisedPretraining

    cfg = setup.config
    return [
        ClipScoreModule(setup.context("clip_score", cfg.clip_score)),
        UnsupervisedPretraining(setup.context("pebble", cfg.pebble)),
    ]


CLIP_SCORE = Method(
    name="clip-score",
    paper_row="CLIP Score",
    description="PEBBLE pre-training, then reward = cosine similarity of CLIP embeddings of the frame and the task "
    "description (optional goal-baseline regularisation); needs --clip-score.checkpoint",
    reward_weights={"clip": 1.0},
    needs_frames=False,
    needs_sim_states=True,
    build=_build,
)
