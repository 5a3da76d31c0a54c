"""The report's cost tables (F_c's candidates, where the hours went), against values worked out by hand."""

from __future__ import annotations

from corerl.analysis.costs import fc_table, wall_split_table
from corerl.analysis.report import Group


def _run(seed: int, hours: float, split: dict | None = None, **summary) -> dict:
    return {
        "summary": {"seed": seed, "wall_hours": hours, "metric": "success", **summary}
        | ({"wall_split_s": split} if split else {})
    }


def _rows(lines: list[str]) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip("|").split("|")] for line in lines if line.startswith("| ") and "---" not in line
    ]


def test_fc_table_bolds_the_first_of_the_highest_scores_and_says_whether_a_refinement_replaced_it():
    core = Group("metaworld/drawer-open", "CoRe", "")
    core.runs += [
        _run(
            1,
            1.0,
            fc_scores={"a": 0.1, "b": 0.3, "c": 0.3, "d": 0.0},
            formal_best="b",
            formal_best_fp=0.61,
            fc_env_steps=40_000,
            fc_score="train",
        ),
        _run(
            0,
            1.0,
            fc_scores={"e": 0.0, "f": 0.0},
            formal_best="x",
            formal_best_fp=0.5,
            fc_env_steps=20_000,
            fc_score="train",
        ),
    ]
    dense = Group("metaworld/drawer-open", "Env Dense", "")
    dense.runs.append(_run(0, 0.5))
    lines = fc_table([core, dense])
    rows = _rows(lines)[1:]  # after the header
    assert [r[2] for r in rows] == ["0", "1"]  # seed order; the run without a search has no row
    assert rows[0][3] == "**0** / 0" and rows[0][5] == "yes"  # all tied: the first proposed, later replaced
    assert rows[1][3] == "10 / **30** / 30 / 0" and rows[1][5] == "no" and rows[1][6] == "0.610"
    assert rows[1][4] == "40,000"
    assert [r[7] for r in rows] == ["`e`", "`b`"]
    assert "mean training-episode success" in "\n".join(lines)
    assert fc_table([dense]) == []


def test_fc_table_says_whether_the_methods_searching_one_task_and_seed_chose_the_same_program():
    scores = {"p": 0.2, "q": 0.5}
    core, frm = Group("metaworld/drawer-open", "CoRe", ""), Group("metaworld/drawer-open", "FRM", "")
    core.runs += [_run(0, 1.0, fc_scores=scores), _run(1, 1.0, fc_scores=scores)]
    frm.runs += [_run(0, 1.0, fc_scores=scores), _run(1, 1.0, fc_scores={"p": 0.6, "q": 0.5})]
    text = "\n".join(fc_table([core, frm]))
    assert "(1 of 2): drawer-open s1: CoRe `q`, FRM `p`." in text
    frm.runs[1] = _run(1, 1.0, fc_scores=scores)
    assert "every method for each of the 2 task-and-seed cells" in "\n".join(fc_table([core, frm]))
    assert "same task and seed" not in "\n".join(fc_table([core]))  # one method: nothing to compare


def test_wall_split_table_gives_mean_seconds_per_part_and_hours_over_the_dense_rows_on_shared_tasks():
    a, b = "metaworld/drawer-open", "metaworld/button-press"
    dense_a, dense_b, core_a, core_b, core_c = (
        Group(a, "Env Dense", ""),
        Group(b, "Env Dense", ""),
        Group(a, "CoRe", ""),
        Group(b, "CoRe", ""),
        Group("metaworld/sweep-into", "CoRe", ""),
    )
    dense_a.runs += [_run(0, 1.0, {"update": 3000.0, "env": 100.0}), _run(1, 2.0, {"update": 5000.0, "env": 300.0})]
    dense_b.runs += [_run(0, 1.0, {"update": 3000.0})]
    core_a.runs += [_run(0, 3.0, {"update": 4000.0, "initial search": 2000.0, "checkpoint": 60.0})]
    core_b.runs += [_run(0, 2.0, {"update": 4000.0, "initial search": 1000.0})]
    core_c.runs += [_run(0, 9.0, {"update": 1.0})]  # no dense run of this task: left out of the ratio
    rows = {r[0]: r for r in _rows(wall_split_table([dense_a, dense_b, core_a, core_b, core_c]))}
    head = _rows(wall_split_table([dense_a, core_a]))[0]
    assert head[:4] == ["method", "n", "update", "initial search"] and "checkpoint" in head
    full = _rows(wall_split_table([dense_a, dense_b, core_a, core_b, core_c]))[0]
    assert rows["Env Dense"][1] == "3" and rows["Env Dense"][full.index("update")] == "3,667"  # (3000+5000+3000)/3
    assert rows["Env Dense"][full.index("env")] == "133"  # (100 + 300 + 0) / 3
    assert rows["CoRe"][full.index("initial search")] == "1,000"  # (2000 + 1000 + 0) / 3
    # per task means: dense 1.5 and 1.0 hours, CoRe 3.0 and 2.0 -> (3 + 2) / (1.5 + 1) = 2.00
    assert rows["CoRe"][-1] == "2.00" and rows["Env Dense"][-1] == "-"
    assert rows["CoRe"][-2] == "4.67"  # (3 + 2 + 9) / 3 runs


def test_wall_split_table_gives_no_ratio_when_a_setting_splits_the_dense_row():
    task = "metaworld/drawer-open"
    two, three, core = (
        Group(task, "Env Dense", "sac.hidden_layers=2"),
        Group(task, "Env Dense", "sac.hidden_layers=3"),
        (Group(task, "CoRe", "")),
    )
    for g, h in ((two, 1.0), (three, 1.7), (core, 2.0)):
        g.runs.append(_run(0, h, {"update": 100.0}))
    rows = {r[0]: r for r in _rows(wall_split_table([two, three, core]))}
    assert rows["CoRe"][-1] == "-"
    assert wall_split_table([Group(task, "CoRe", "", [_run(0, 1.0)])]) == []
