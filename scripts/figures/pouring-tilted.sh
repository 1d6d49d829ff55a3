#!/usr/bin/env bash
# Tilted-view pouring (the paper's rotated monitor): pouring-tilted-v2, mean ± 2σ per level.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS="$CACHED/suites"
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites pouring-tilted-v2 tcn:models/tcn-pouring-64
  RESULTS="$WORK"
fi
figure pouring-tilted --results "$RESULTS" --out "$OUT"
