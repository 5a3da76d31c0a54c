"""Issue 38's SAC-depth rule, written before the 3-layer runs had finished (2026-12-20, 22:50 UTC; only seed 0's
2-layer runs and drawer-open's 3-layer run were done, all three at 0 % or 100 % as the 2-layer sweep-100k rows).

Over the 6 runs per depth (drawer-open and button-press x seeds 0-2, env-dense, 100k, metaworld preset):
  1. the IQM of the final evaluation success (10 episodes);
  2. if those are equal, the IQM of the mean success over the evaluation curve (10k, ..., 100k: how early it learns);
  3. if those are equal too, 2 layers (the paper's table, and 1.67x cheaper a step here).
Prints the chosen depth (2 or 3) on the last line; exits 1 while any of the 12 runs is unfinished.
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import trim_mean

root = Path(sys.argv[1] if len(sys.argv) > 1 else "/work/runs/sweep-depth")
scores = {2: ([], []), 3: ([], [])}
for task in ("drawer-open", "button-press"):
    for layers in (2, 3):
        for seed in (0, 1, 2):
            path = root / f"metaworld-{task}_env-dense_sac.hidden_layers={layers}_s{seed}" / "summary.json"
            if not path.exists():
                print(f"unfinished: {path.parent.name}")
                sys.exit(1)
            s = json.loads(path.read_text())
            scores[layers][0].append(s["final_eval_success"])
            scores[layers][1].append(float(np.mean([e["success"] for e in s["eval_curve"]])))
final = {k: trim_mean(v[0], 0.25) for k, v in scores.items()}
curve = {k: trim_mean(v[1], 0.25) for k, v in scores.items()}
for k in (2, 3):
    print(f"{k} layers: final success {scores[k][0]} IQM {final[k]:.3f}; curve mean IQM {curve[k]:.3f}")
if final[3] != final[2]:
    print(3 if final[3] > final[2] else 2)
elif curve[3] != curve[2]:
    print(3 if curve[3] > curve[2] else 2)
else:
    print(2)
