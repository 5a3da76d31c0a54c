#!/usr/bin/env bash
# The residual reward's quality on the honest teacher (docs/results.md, "Residual reward"): rho with true progress
# after 300 labels, trained session by session as in a run, seeds 0-2.
#
#   bash docs/evidence/rrm-study.sh tau    [OUT]   # alpha in {0, 5} x tau in {1, 0.1, 0.03}, sweep-into and drawer-open
#   bash docs/evidence/rrm-study.sh levers [OUT]   # the reward learner's levers, one at a time, both tasks
#   bash docs/evidence/rrm-study.sh init   [OUT]   # seeds 0-2's labels, reward models seeded 100 and 200 (--model-seed)
#   TASKS=drawer-open bash docs/evidence/rrm-study.sh levers [OUT]   # one task only
#
# Two single-thread processes at a time (one per core), one folder per seed: OUT/<study>/<task>/s<seed> (init:
# s<seed>-m<model seed>; the third model of each seed's labels is the tau study's, seeded as the labels). Every result
# is kept in its rrm_results.jsonl as it is made; rerunning a mode continues where a killed one stopped (a seed's
# labels are the same every time). If every seed succeeded it ends by printing, per study and task, the table over
# the seeds from those results (merged into OUT/<study>/<task>/rrm_results.jsonl: each seed's rollouts and labels
# are made again, a minute, but no model is trained again). Default OUT: runs/rrm-study.
set -euo pipefail
mode=${1:?tau, levers or init}; out=${2:-runs/rrm-study}
corerl=${CORERL:-corerl}
export OMP_NUM_THREADS=1  # one torch thread per process

case $mode in
  tau) studies=("tau --kl-weights 0,5 --temperatures 1,0.1,0.03"); tasks=(sweep-into drawer-open) ;;
  levers)
    # each at the paper's alpha = 5, tau = 1: compared, seed by seed on the same labels, with the tau study's row
    studies=(
      "epochs-30 --kl-weights 5 --rrm.max-epochs 30 --rrm.early-stop-accuracy 1"
      "shift-4 --kl-weights 5 --rrm.augment-shift 4"
      "decay-0.01 --kl-weights 5 --rrm.weight-decay 0.01"
      "smoothing-0.1 --kl-weights 5 --rrm.label-smoothing 0.1"
      "frame-84 --kl-weights 5 --frame-size 84"
      "all-3 --kl-weights 5 --rrm.augment-shift 4 --rrm.weight-decay 0.01 --rrm.label-smoothing 0.1"
    )
    tasks=(drawer-open sweep-into) ;;  # drawer-open first: the task below the goal at the paper's settings
  init) studies=("init --kl-weights 5"); tasks=(drawer-open sweep-into) ;;
  *) echo "rrm-study.sh: unknown mode $mode (tau, levers or init)" >&2; exit 2 ;;
esac
models=(""); [ "$mode" = init ] && models=(100 200)  # "": one model per seed, seeded as its labels
if [ -n "${TASKS:-}" ]; then read -r -a tasks <<< "$TASKS"; fi  # e.g. TASKS=drawer-open: that task only

failed=()
reap() {  # wait for one job; remember its folder if it failed
  local pid
  wait -n -p pid || failed+=("${dirs[$pid]}")
}
declare -A dirs
for entry in "${studies[@]}"; do
  read -r name args <<< "$entry"
  for task in "${tasks[@]}"; do
    for seed in 0 1 2; do
      for model in "${models[@]}"; do
        dir="$out/$name/$task/s$seed${model:+-m$model}"
        mkdir -p "$dir"
        while [ "$(jobs -rp | wc -l)" -ge 2 ]; do reap; done
        # shellcheck disable=SC2086
        "$corerl" rrm --task "metaworld/$task" --labels 300 --seed "$seed" --out "$dir" $args \
          ${model:+--model-seed $model} >> "$dir/rrm.log" 2>&1 &
        dirs[$!]=$dir
      done
    done
  done
done
while [ "$(jobs -rp | wc -l)" -gt 0 ]; do reap; done
if [ ${#failed[@]} -gt 0 ]; then
  echo "rrm-study.sh: failed (see rrm.log there; rerun to continue): ${failed[*]}" >&2
  exit 1
fi
if [ "$mode" = init ]; then  # rho per model on each seed's labels; the tau study's row is the third model
  for task in "${tasks[@]}"; do
    echo "== init, metaworld/$task, 300 labels, alpha 5, tau 1: rho per (label seed, model seed)"
    for dir in "$out/init/$task"/s*-m*; do
      echo "$(basename "$dir"): $(grep -o '"spearman": [-0-9.e]*' "$dir/rrm_results.jsonl")"
    done
  done
  exit 0
fi
for entry in "${studies[@]}"; do
  read -r name args <<< "$entry"
  for task in "${tasks[@]}"; do
    cat "$out/$name/$task"/s[012]/rrm_results.jsonl > "$out/$name/$task/rrm_results.jsonl"
    echo "== $name, metaworld/$task, 300 labels, seeds 0-2"
    # shellcheck disable=SC2086
    "$corerl" rrm --task "metaworld/$task" --labels 300 --seeds 0,1,2 --out "$out/$name/$task" $args | tail -n 8
  done
done
