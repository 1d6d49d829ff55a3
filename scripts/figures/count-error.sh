#!/usr/bin/env bash
# The paper's counting figure: n_final - n_goal vs n_goal (mean ± std over the 50 tasks of each
# goal), every embedder of counting-v3 and counting-ood-v3.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  for s in counting-v3 counting-ood-v3; do eval_suites "$s" oracle pixels random-init tcn:$COUNTING_MODEL; done
  RESULTS="$WORK"
fi
figure count-error --results "$RESULTS" --out "$OUT"
