#!/usr/bin/env bash
# The paper's pouring figure: final - goal particles vs desired fullness (mean ± 2σ over the 20
# trials of each level), every embedder of pouring-v3.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites pouring-v3 oracle pixels tcn:$POURING_MODEL
  RESULTS="$WORK"
fi
figure pouring-error --results "$RESULTS" --out "$OUT"
