#!/usr/bin/env bash
# The ablation sweep of docs/results.md (issue 40), run from a tree frozen at 1645942 for all its trials:
#   git worktree add /work/frozen-ablation 1645942 && (cd /work/frozen-ablation && make .venv/.installed)
#   cp -r docs/evidence/sweep-ablation RUNS/sweep-ablation     # on a new machine: the finished trials, so none reruns
#   cd RUNS && nohup bash /path/to/sweep-ablation.sh >> chain.log 2>&1 &
# TASKS, METHODS, SEEDS narrow one invocation to a sub-grid of the same folder (each trial's config is checked as
# for the full grid; a rerun of the full grid writes the full grid back into sweep.json). FROZEN: the frozen tree;
# ARCHIVE: where each finished trial is copied (default: this repository's docs/evidence/sweep-ablation).
here=$(cd "$(dirname "$0")" && pwd)
exec "${FROZEN:-/work/frozen-ablation}/.venv/bin/corerl" sweep \
  --tasks "${TASKS:-metaworld/drawer-open,metaworld/button-press,metaworld/sweep-into}" \
  --methods "${METHODS:-core,frm,rrm,env-dense,rl-vlm-f}" --seeds "${SEEDS:-0,1,2}" \
  --steps 100000 --set checkpoint_every=5000 --set sac.hidden_layers=3 \
  --engine local --max-concurrent 2 --cpus-per-trial 1 --status-every 300 \
  --archive "${ARCHIVE:-$here/sweep-ablation}" --out sweep-ablation
