"""Why button-press's simulated-VLM labels are mostly "no preference": how many of `corerl teacher-stats`'s pairs
show both clips done, neither started, or tied true progress (docs/results.md, "Teacher statistics").

    python docs/evidence/teacher-ties.py metaworld/button-press metaworld/drawer-open metaworld/soccer

The same pairs as `corerl teacher-stats --task T --pairs 400 --episodes 20` (seed 0). Reads ground truth: an
analysis, never a method.
"""

import sys

import numpy as np

from corerl.analysis.standalone import label_rollout_pairs
from corerl.config.sections import TeacherConfig
from corerl.types import NO_PREFERENCE
from corerl.tasks.visible import visible_state

for task in sys.argv[1:]:
    _, _, pairs, labels = label_rollout_pairs(task, TeacherConfig(), 400, 20, 20, 0)
    view = visible_state(task)

    def completion(segment):
        return view.completion(view.read(segment.obs, view, 1.0))  # no perception noise, no confusion

    done = np.mean([min(completion(p.first)[-1], completion(p.second)[-1]) > 0.93 for p in pairs])
    unstarted = np.mean([max(completion(p.first).max(), completion(p.second).max()) < 0.25 for p in pairs])
    gaps = np.array([abs(p.first.progress.mean() - p.second.progress.mean()) for p in pairs])
    tied, exact = np.mean(gaps < 0.01), np.mean(gaps <= 1e-6)  # within 0.01; the label statistics' own tie
    no_pref = np.mean([label.y == NO_PREFERENCE for label in labels if label is not None])
    print(
        f"{task}: both clips end done {100 * done:.1f} %, neither started {100 * unstarted:.1f} %, "
        f"true progress within 0.01 {100 * tied:.1f} % (tied exactly {100 * exact:.1f} %), "
        f"no preference {100 * no_pref:.1f} %"
    )
