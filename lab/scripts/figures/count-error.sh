#!/usr/bin/env bash
# The paper's counting figure: n_final - n_goal vs n_goal (mean ± std over the 50 tasks of each
# goal), every embedder of counting-96-v1 and counting-ood-96-v1.
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("${COUNTING_ROWS[@]}" "${COUNTING_OOD_ROWS[@]}")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-96-v1 "${COUNTING_EMBEDDERS[@]}"
  eval_suites counting-ood-96-v1 "${COUNTING_OOD_EMBEDDERS[@]}"
  RESULTS=("${ROWS[@]}")
fi
figure count-error --results "${RESULTS[@]}" --out "$OUT"
