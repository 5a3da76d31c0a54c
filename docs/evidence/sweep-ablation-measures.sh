#!/usr/bin/env bash
# What the ablation sweep's archive cannot measure later (issue 40), measured from each finished trial of
# RUNS/sweep-ablation while its checkpoint and label database exist, into the trial's archived folder:
#   reward_quality.json (+ .png)  Fig. 6 records of core/frm/rrm/rl-vlm-f (`corerl reward-quality` reads them back)
#   labels-visible.json           its stored labels against the stand-in without noise (`corerl agreement --against
#                                 visible --json`): how often a preference was stated where the shown frames look alike
#   labels-truth.json             against ground truth (`--against truth --json`): Fig. 5's incorrect share split into
#                                 the worse segment preferred and a preference where true progress ties
# A rerun measures only what is missing:
#   bash docs/evidence/sweep-ablation-measures.sh          # RUNS: the folder holding sweep-ablation (/work/runs)
#   corerl report docs/evidence/sweep-ablation     # as tables ("Reward quality", "Labels against ...")
#   corerl reward-quality docs/evidence/sweep-ablation --out docs/evidence/sweep-ablation   # Fig. 6's plot, all trials
# ARCHIVE: the archive (default: docs/evidence/sweep-ablation); EPISODES: held-out expert episodes (10).
# It runs this repository's corerl (reward_quality.json names its commit) at one thread, beside the sweep.
here=$(cd "$(dirname "$0")" && pwd)
runs=${RUNS:-/work/runs}/sweep-ablation
archive=${ARCHIVE:-$here/sweep-ablation}
corerl=${CORERL:-$here/../../.venv/bin/corerl}
[[ -d $runs ]] || { echo "no sweep folder $runs (set RUNS)" >&2; exit 2; }
failed=0
for trial in "$runs"/*_core_s* "$runs"/*_frm_s* "$runs"/*_rrm_s* "$runs"/*_rl-vlm-f_s*; do
  name=$(basename "$trial")
  target="$archive/$name"
  [[ -f $trial/summary.json && -f $target/summary.json ]] || continue
  if [[ -f $trial/checkpoints/latest.pt && ! -f $target/reward_quality.json ]]; then
    echo "[$(date +%T)] $name: reward quality"
    OMP_NUM_THREADS=1 nice -n 5 "$corerl" reward-quality "$trial" --episodes "${EPISODES:-10}" --out "$target" \
      || { echo "  $name: reward quality failed" >&2; failed=1; }
  fi
  for against in visible truth; do
    [[ -f $trial/preferences.sqlite && ! -f $target/labels-$against.json ]] || continue
    echo "[$(date +%T)] $name: labels against $([[ $against == visible ]] && echo "the visible frames" || echo "ground truth")"
    if OMP_NUM_THREADS=1 nice -n 5 "$corerl" agreement "$trial" --against $against --json > "$target/.labels-$against.tmp"; then
      mv "$target/.labels-$against.tmp" "$target/labels-$against.json"
    else
      rm -f "$target/.labels-$against.tmp"; echo "  $name: agreement --against $against failed" >&2; failed=1
    fi
  done
done
exit $failed
