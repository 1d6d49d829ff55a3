#!/usr/bin/env bash
# Distance to go along closed-loop rollouts (the shipped TCNs and pixels, 96 px suites) and along
# held-out reference sequences (the models' offline reports).
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS=("$C96/counting-96-v1-tcn-gn-96-cycle2" "$C96/counting-96-v1-pixels" \
         "$P96/pouring-96-v1-tcn-gn-pouring-96-v4" "$F96/pouring-96-v1-pixels" \
         "$COUNTING_MODEL/offline-test.json" "$POURING_MODEL/offline-test.json")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-96-v1 pixels "tcn:$COUNTING_MODEL"
  eval_suites pouring-96-v1 pixels "tcn:$POURING_MODEL"
  offline_reports counting "tcn:$COUNTING_MODEL"
  offline_reports pouring "tcn:$POURING_MODEL"
  RESULTS=("${ROWS[@]}")
fi
figure distance-to-go --results "${RESULTS[@]}" --out "$OUT"
