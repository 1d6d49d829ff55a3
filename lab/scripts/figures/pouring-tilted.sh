#!/usr/bin/env bash
# The paper's tilted-monitor figure: pouring-tilted-96-v1 (the camera rolled 15-25 degrees, never
# seen in training), the TCNs and the supervised ceiling.
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("${TILTED_ROWS[@]}")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites pouring-tilted-96-v1 "${TILTED_EMBEDDERS[@]}"
  RESULTS=("${ROWS[@]}")
fi
figure pouring-tilted --results "${RESULTS[@]}" --out "$OUT"
