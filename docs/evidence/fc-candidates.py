"""The F_c table of docs/results.md: each initial-search candidate's training success, read from run folders.

    python docs/evidence/fc-candidates.py [--by-seed] RUN_OR_SWEEP_DIR...

For every run folder with an F_c search (``formal/search.jsonl`` and ``formal/fc/<i>_<id>/``), one row per
candidate of the first search, in the order proposed: the training episodes it solved, how many of those came in
the random-action phase (``random_steps``, before any SAC update, so before its reward program could matter), its
F_c score as the search recorded it, and its policy's final evaluation. A run needs only to be past its search (a
trial stopped after it counts). ``--by-seed``: one row per task and candidate, a column per seed (the offline
proposer writes the same candidates on every seed of a task). Reads files only; imports nothing of corerl.
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def first_search(run: Path) -> list[dict]:
    """The first search's scored candidates, in the order proposed (the search log's iteration-0 lines)."""
    lines = [json.loads(line) for line in (run / "formal" / "search.jsonl").read_text().splitlines() if line]
    return [e for e in lines if e.get("iteration") == 0 and "id" in e]


def candidate_row(run: Path, index: int, entry: dict) -> dict:
    """Training and evaluation success of candidate ``index`` (1-based) from its own folder."""
    folder = run / "formal" / "fc" / f"{index}_{entry['id']}"
    config = json.loads((folder / "config.json").read_text())
    rows = list(csv.DictReader((folder / "metrics.csv").open()))
    solved = [int(r["step"]) for r in rows if r["success"] not in ("", "0", "0.0")]
    summary = json.loads((folder / "summary.json").read_text())
    episodes = config["eval_episodes"]
    return {
        "index": index,
        "id": entry["id"],
        "episodes": len(rows),
        "solved": len(solved),
        "solved_random": sum(step <= config["random_steps"] for step in solved),
        "fc": entry.get("fc"),
        "chosen": bool(entry.get("chosen")),
        "eval": round(summary["final_eval_success"] * episodes),
        "eval_episodes": episodes,
    }


def runs_under(paths: list[Path]) -> list[Path]:
    """Every run folder with an F_c search at or under ``paths``, sorted by name."""
    found = set()
    for path in paths:
        found |= {log.parent.parent for log in path.glob("**/formal/search.jsonl") if (log.parent / "fc").is_dir()}
    return sorted(found)


def by_seed(runs: list[Path]) -> None:
    """Per task and candidate: each seed's training episodes solved (random-phase ones in brackets) and final
    evaluation, the chosen candidate's cell in bold; and on which seeds it was chosen ("tie": its score was not the
    only highest, so the search's order chose it)."""
    cells: dict[tuple[str, int], dict] = {}
    seeds: set[int] = set()
    for run in runs:
        task, _, seed = run.name.rpartition("_s")
        task = task.rsplit("_", 1)[0].removeprefix("metaworld-")
        seeds.add(int(seed))
        entries = first_search(run)
        scores = [e.get("fc") for e in entries if e.get("fc") is not None]
        tie = scores.count(max(scores, default=None)) > 1  # chosen by order, not by its score
        for index, entry in enumerate(entries, start=1):
            row = cells.setdefault((task, index), {"id": entry["id"], "chosen": []})
            if entry.get("status") != "ok":
                row[int(seed)] = "rejected"
                continue
            r = candidate_row(run, index, entry)
            random = f" [{r['solved_random']}]" if r["solved_random"] else ""
            text = f"{r['solved']}{random} ({r['eval']}/{r['eval_episodes']})"
            row[int(seed)] = f"**{text}**" if r["chosen"] else text
            if r["chosen"]:
                row["chosen"].append(f"s{seed}" + (" (tie)" if tie else ""))
    order = sorted(seeds)
    print("| task | candidate | id | " + " | ".join(f"seed {s}" for s in order) + " | chosen on |")
    print("|---|---|---|" + "---|" * len(order) + "---|")
    for (task, index), row in sorted(cells.items()):
        shown = " | ".join(row.get(s, "-") for s in order)
        print(f"| {task} | {index} | `{row['id']}` | {shown} | {', '.join(sorted(row['chosen'])) or '-'} |")


def main(argv: list[str]) -> int:
    pivot = "--by-seed" in argv
    argv = [a for a in argv if a != "--by-seed"]
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    runs = runs_under([Path(a) for a in argv])
    if pivot:
        by_seed(runs)
        return 0
    print("| run | candidate | id | training episodes solved | of them random-phase | F_c | final evaluation |")
    print("|---|---|---|---|---|---|---|")
    for run in runs:
        for index, entry in enumerate(first_search(run), start=1):
            if entry.get("status") != "ok":
                print(f"| {run.name} | {index} | `{entry['id']}` | rejected: {entry.get('reason', '')} | | | |")
                continue
            r = candidate_row(run, index, entry)
            fc = "-" if r["fc"] is None else f"{r['fc']:.2f}" + (" (chosen)" if r["chosen"] else "")
            print(
                f"| {run.name} | {index} | `{r['id']}` | {r['solved']} of {r['episodes']} | {r['solved_random']} | "
                f"{fc} | {r['eval']} / {r['eval_episodes']} |"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
