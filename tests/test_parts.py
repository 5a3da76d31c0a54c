"""The report's table of the reward's parts in training, against values worked out by hand."""

from __future__ import annotations

import numpy as np
import pytest

from corerl.analysis.parts import episode_parts, reward_parts_table
from corerl.analysis.report import Group


def _run(episodes: list[tuple[int, float, float, float | None]], resets: list[int], weights: dict) -> dict:
    """A run whose metrics rows are (step, progress, formal_return, residual_return or None)."""
    rows = []
    for step, progress, formal, residual in episodes:
        row = {"step": str(step), "progress": str(progress), "formal_return": str(formal)}
        if residual is not None:
            row["residual_return"] = str(residual)
        rows.append(row)
    return {"rows": rows, "summary": {"critic_reset_steps": resets, "reward_weights": weights}}


def test_only_the_episodes_after_the_switch_count_and_each_part_is_ranked_against_progress():
    run = _run(
        [
            (100, 0.9, 500.0, 0.0),  # before the switch at step 100: left out
            (200, 0.1, 10.0, 30.0),
            (300, 0.5, 20.0, 10.0),
            (400, 0.9, 30.0, 20.0),
        ],
        resets=[100],
        weights={"formal": 0.5, "residual": 0.5},
    )
    parts = episode_parts(run)
    assert parts["episodes"]["n"] == 3
    assert parts["formal"]["per_step"] == pytest.approx(0.2)  # (0.1 + 0.2 + 0.3) / 3 per step of 100
    assert parts["formal"]["spread"] == pytest.approx(np.std([0.1, 0.2, 0.3]))
    assert parts["formal"]["rho"] == pytest.approx(1.0)  # 10 < 20 < 30 as 0.1 < 0.5 < 0.9
    assert parts["residual"]["rho"] == pytest.approx(-0.5)  # ranks (3, 1, 2) against (1, 2, 3)
    line = [r for r in reward_parts_table([Group("metaworld/drawer-open", "CoRe", "", [run])]) if "drawer" in r][0]
    assert "0.50 × +0.200 ± 0.082; ρ 1.00" in line and "ρ -0.50" in line and line.endswith("| 3 | 1 |")


def test_a_run_without_a_critic_reset_counts_every_episode_and_a_missing_part_is_a_dash():
    run = _run([(500, 0.0, 5.0, None), (1000, 1.0, 5.0, None)], resets=[], weights={"formal": 1.0})
    parts = episode_parts(run)
    assert parts["episodes"]["n"] == 2 and "residual" not in parts
    assert np.isnan(parts["formal"]["rho"])  # a constant part has no rank order
    line = reward_parts_table([Group("metaworld/drawer-open", "FRM", "", [run])])[-1]
    assert "| - |" in line and "1.00 × +0.010 ± 0.000; ρ -" in line
    dense = {"rows": [{"step": "500", "progress": "0.1"}], "summary": {}}
    assert episode_parts(dense) is None and reward_parts_table([Group("t/x", "Env Dense", "", [dense])]) == []
