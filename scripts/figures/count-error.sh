#!/usr/bin/env bash
# The paper's counting figure: n_final - n_goal vs n_goal (mean ± std over the 50 tasks of each
# goal), every embedder of counting-v2 and counting-ood-v2.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  for s in counting-v2 counting-ood-v2; do eval_suites "$s" oracle pixels random-init tcn:models/tcn-counting-64; done
  RESULTS="$WORK"
fi
figure count-error --results "$RESULTS" --out "$OUT"
