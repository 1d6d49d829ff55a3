#!/usr/bin/env bash
# Each embedder beside the others: every leaderboard table's headline metric with its 95 %
# stratified bootstrap interval, from the committed world-v3 results.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  for s in counting-v3 counting-ood-v3; do eval_suites "$s" oracle pixels tcn:$COUNTING_MODEL; done
  eval_suites pouring-v3 oracle pixels tcn:$POURING_MODEL
  RESULTS="$WORK"
fi
figure embedders --results "$RESULTS" --out "$OUT"
