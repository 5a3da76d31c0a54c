"""corerl's P(X > Y) and performance profile against rliable's on the same score matrices."""

import json
import sys
from pathlib import Path

import numpy as np
from rliable import library as rly
from rliable import metrics

root = Path(sys.argv[1])
scores = {}
for run in sorted(root.iterdir()):
    f = run / "summary.json"
    if f.exists():
        s = json.loads(f.read_text())
        scores.setdefault(s["paper_row"], {}).setdefault(s["task"], []).append(100 * s["final_eval_success"])
tasks = sorted(next(iter(scores.values())))
mat = {m: np.array([v[t] for t in tasks]).T for m, v in scores.items()}  # [runs, tasks]
print({m: x.tolist() for m, x in mat.items()})
pairs = {"CoRe,Env Dense": (mat["CoRe"], mat["Env Dense"])}
point, ci = rly.get_interval_estimates(pairs, metrics.probability_of_improvement, reps=2000)
print("rliable P(CoRe > Env Dense):", point, ci)
taus = np.linspace(0, 100, 101)
dists, cis = rly.create_performance_profile(mat, taus, reps=2000)
for m in mat:
    print(
        "rliable profile",
        m,
        "at tau 0, 29, 30, 69, 70, 89, 90, 99:",
        dists[m][[0, 29, 30, 69, 70, 89, 90, 99]].round(3).tolist(),
        "CI low at 0:",
        cis[m][0][0].round(3),
        "high at 0:",
        cis[m][1][0].round(3),
    )
