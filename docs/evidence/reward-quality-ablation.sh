#!/usr/bin/env bash
# Fig. 6 records of the ablation sweep (issue 40), measured while the trials' checkpoints exist: each finished
# core/frm/rrm/rl-vlm-f trial of RUNS/sweep-ablation gets reward_quality.json (and its plot) in its archived folder,
# so the archive, which keeps no checkpoint, can still be reported. A rerun measures only what is missing:
#   bash docs/evidence/reward-quality-ablation.sh          # RUNS: the folder holding sweep-ablation (/work/runs)
#   corerl reward-quality docs/evidence/sweep-ablation --out docs/evidence/sweep-ablation   # the table, all trials
# It runs this repository's corerl (reward_quality.json names its commit) at one thread, beside the sweep.
here=$(cd "$(dirname "$0")" && pwd)
runs=${RUNS:-/work/runs}/sweep-ablation
corerl=${CORERL:-$here/../../.venv/bin/corerl}
for trial in "$runs"/*_core_s* "$runs"/*_frm_s* "$runs"/*_rrm_s* "$runs"/*_rl-vlm-f_s*; do
  name=$(basename "$trial")
  target="$here/sweep-ablation/$name"
  [[ -f $trial/summary.json && -f $trial/checkpoints/latest.pt && -f $target/summary.json ]] || continue
  [[ -f $target/reward_quality.json ]] && continue
  echo "[$(date +%T)] $name"
  OMP_NUM_THREADS=1 nice -n 5 "$corerl" reward-quality "$trial" --out "$target" || exit 1
done
