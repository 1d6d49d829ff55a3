#!/usr/bin/env bash
# Each embedder beside the others: every leaderboard table's headline metric with its 95 %
# stratified bootstrap interval, from the committed world-v2 results.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  for s in counting-v2 counting-ood-v2; do eval_suites "$s" oracle pixels tcn:models/tcn-counting-64; done
  eval_suites pouring-v2 oracle pixels tcn:models/tcn-pouring-64
  RESULTS="$WORK"
fi
figure embedders --results "$RESULTS" --out "$OUT"
