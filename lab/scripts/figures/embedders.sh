#!/usr/bin/env bash
# Every table's headline metric per embedder, with its interval: the 96 px suites.
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("${COUNTING_ROWS[@]}" "${COUNTING_OOD_ROWS[@]}" "${POURING_ROWS[@]}" "${TILTED_ROWS[@]}")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-96-v1 "${COUNTING_EMBEDDERS[@]}"
  eval_suites counting-ood-96-v1 "${COUNTING_OOD_EMBEDDERS[@]}"
  eval_suites pouring-96-v1 "${POURING_EMBEDDERS[@]}"
  eval_suites pouring-tilted-96-v1 "${TILTED_EMBEDDERS[@]}"
  RESULTS=("${ROWS[@]}")
fi
figure embedders --results "${RESULTS[@]}" --out "$OUT"
