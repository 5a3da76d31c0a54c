"""The image-level simulated VLM's calibration (RL-VLM-F's single-frame queries), as the video level's was made.

The video level's two global multipliers (``teacher.noise_scale``, ``teacher.threshold_scale``, 1.0 with the
per-task values baked in) were set once so that ``corerl teacher-stats --pairs 400 --episodes 20`` (seed 0) lands
near the paper's Fig. 5 video level averaged over the 7 MetaWorld tasks. This does the same for the image level:
the same rollouts, 400 pairs of 1-step segments (RL-VLM-F's queries, ``rlvlmf.segment``), the teacher shown one
frame per image, over a grid of the image level's two extra multipliers; it prints every grid point's 7-task mean
and the one nearest Fig. 5's image level (41.6 / 15.6 / 42.8), by squared distance over the three shares.

    python docs/evidence/teacher-image-calibration.py [--seed 0] [--pairs 400] [--episodes 20]

Ground truth is read here only to score the answers, as ``teacher-stats`` does.
"""

import argparse
from dataclasses import replace

import numpy as np

from corerl.analysis.labels import label_stats
from corerl.analysis.standalone import label_rollout_pairs
from corerl.config import TeacherConfig
from corerl.feedback.teachers import PAPER_RATES, SimulatedVLM

TASKS = ("soccer", "sweep-into", "drawer-open", "button-press", "dial-turn", "hammer", "peg-insert")
NOISE = (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5)
THRESHOLD = (1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)

parser = argparse.ArgumentParser()
parser.add_argument("--seed", type=int, default=0)
parser.add_argument("--pairs", type=int, default=400)
parser.add_argument("--episodes", type=int, default=20)
parser.add_argument("--segment", type=int, default=1)
args = parser.parse_args()

pairs = {}  # teacher-stats' pairs (its rollouts and sampling); the video-level labels it also returns go unused
for task in TASKS:
    name = f"metaworld/{task}"
    pairs[name] = label_rollout_pairs(name, TeacherConfig(), args.pairs, args.episodes, args.segment, args.seed)[2]


def mix(noise: float, threshold: float) -> tuple[np.ndarray, dict]:
    config = replace(TeacherConfig(), image_noise_scale=noise, image_threshold_scale=threshold)
    rows = {}
    for name, sampled in pairs.items():
        stats = label_stats(sampled, SimulatedVLM(config, args.seed, name, 1, "image").label(sampled))
        rows[name] = [stats["correct_pct"], stats["incorrect_pct"], stats["no_preference_pct"]]
    return np.mean(list(rows.values()), axis=0), rows


target = np.array(PAPER_RATES["image"])
print(f"7 MetaWorld tasks, {args.pairs} pairs of {args.segment}-step segments each, seed {args.seed}, one frame shown")
print("\n| image noise x | image threshold x | correct % | incorrect % | no preference % | distance |")
print("|---|---|---|---|---|---|")
best = None
for noise in NOISE:
    for threshold in THRESHOLD:
        mean, _ = mix(noise, threshold)
        distance = float(np.sqrt(((mean - target) ** 2).sum()))
        print(f"| {noise} | {threshold} | {mean[0]:.1f} | {mean[1]:.1f} | {mean[2]:.1f} | {distance:.1f} |")
        if best is None or distance < best[0]:
            best = (distance, noise, threshold)
distance, noise, threshold = best
mean, rows = mix(noise, threshold)
paper = " / ".join(f"{t:.1f}" for t in target)
print(f"\nnearest Fig. 5's image level ({paper}): image noise x {noise}, image threshold x {threshold}")
print("\n| task | correct % | incorrect % | no preference % |\n|---|---|---|---|")
for name, r in rows.items():
    print(f"| {name.split('/')[1]} | {r[0]:.1f} | {r[1]:.1f} | {r[2]:.1f} |")
print(f"| **mean of 7** | **{mean[0]:.1f}** | **{mean[1]:.1f}** | **{mean[2]:.1f}** |")
