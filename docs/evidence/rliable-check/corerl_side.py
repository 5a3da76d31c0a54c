import json
import sys
from pathlib import Path

import numpy as np

from corerl.analysis.stats import performance_profile, probability_of_improvement

root = Path(sys.argv[1])
scores = {}
for run in sorted(root.iterdir()):
    f = run / "summary.json"
    if f.exists():
        s = json.loads(f.read_text())
        scores.setdefault(s["paper_row"], {}).setdefault(s["task"], []).append(100 * s["final_eval_success"])
tasks = sorted(next(iter(scores.values())))
strata = {m: [v[t] for t in tasks] for m, v in scores.items()}
print("corerl P(CoRe > Env Dense):", probability_of_improvement(strata["CoRe"], strata["Env Dense"]))
taus = np.linspace(0, 100, 101)
for m, st in strata.items():
    p, lo, hi = performance_profile(st, taus)
    print(
        "corerl profile",
        m,
        "at tau 0, 29, 30, 69, 70, 89, 90, 99:",
        p[[0, 29, 30, 69, 70, 89, 90, 99]].round(3).tolist(),
        "CI low at 0:",
        round(lo[0], 3),
        "high at 0:",
        round(hi[0], 3),
    )
