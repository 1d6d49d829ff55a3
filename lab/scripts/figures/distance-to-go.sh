#!/usr/bin/env bash
# Distance to go along closed-loop rollouts (the shipped TCNs, the paper's network beside them,
# and pixels, 96 px suites) and along held-out reference sequences (the models' offline
# reports): the paper's network keeps the falling distance of the paper's figure 10 along the
# reference sequences, the normalized variants lose it early in the task (the scorecard's
# distance-reference rows).
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("$C96/counting-96-v1-tcn-gn-96-cycle2" "$C96/counting-96-v1-tcn-96" "$C96/counting-96-v1-pixels" \
         "$P96/pouring-96-v1-tcn-gn-pouring-96-v4" "$P96/pouring-96-v1-tcn-pouring-96-v4" "$F96/pouring-96-v1-pixels" \
         "$COUNTING_MODEL/offline-test.json" "$COUNTING_PAPER/offline-test.json" \
         "$POURING_MODEL/offline-test.json" "$POURING_PAPER/offline-test.json")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-96-v1 pixels "tcn:$COUNTING_MODEL" "tcn:$COUNTING_PAPER"
  eval_suites pouring-96-v1 pixels "tcn:$POURING_MODEL" "tcn:$POURING_PAPER"
  offline_reports counting "tcn:$COUNTING_MODEL" "tcn:$COUNTING_PAPER"
  offline_reports pouring "tcn:$POURING_MODEL" "tcn:$POURING_PAPER"
  RESULTS=("${ROWS[@]}")
fi
figure distance-to-go --results "${RESULTS[@]}" --out "$OUT"
