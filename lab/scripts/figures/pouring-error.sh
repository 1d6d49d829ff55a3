#!/usr/bin/env bash
# The paper's pouring figure: error in particles vs desired fullness (mean ± 2σ), every embedder
# of pouring-96-v1.
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("${POURING_ROWS[@]}")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites pouring-96-v1 "${POURING_EMBEDDERS[@]}"
  RESULTS=("${ROWS[@]}")
fi
figure pouring-error --results "${RESULTS[@]}" --out "$OUT"
