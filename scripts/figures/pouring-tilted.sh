#!/usr/bin/env bash
# Tilted-view pouring (the paper's rotated monitor): pouring-tilted-v3, mean ± 2σ per level.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites pouring-tilted-v3 tcn:$POURING_MODEL
  RESULTS="$WORK"
fi
figure pouring-tilted --results "$RESULTS" --out "$OUT"
