#!/bin/bash
# 30k-step env-dense drawer-open, seeds 0 and 1: the new fused update (150f73a) beside the old one (e9094d5).
# Reproduce: two worktrees of corerl, `git worktree add wt-perf-new 150f73a` and `git worktree add wt-perf-old
# e9094d5`, beside a corerl checkout with its .venv (`make .venv/.installed`); set WORK to their folder.
WORK=${WORK:-/work}
cd "$(dirname "$0")"
for seed in 0 1; do
  for side in new old; do
    core=$([ $side = new ] && echo 0 || echo 1)
    [ -f $side-s$seed/summary.json ] && continue
    PYTHONPATH=$WORK/wt-perf-$side/src taskset -c $core $WORK/main/.venv/bin/corerl train --task metaworld/drawer-open \
      --method env-dense --preset metaworld --steps 30000 --seed $seed --torch-threads 1 --eval-every 5000 \
      --eval-episodes 10 --no-video --out $side-s$seed > $side-s$seed.log 2>&1 &
  done
  wait
done
