#!/usr/bin/env bash
# Reference-sequence 1-NN confusion on held-out test episodes: the shipped 96 px TCNs and pixels.
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=("$COUNTING_MODEL/offline-test.json" "$POURING_MODEL/offline-test.json" \
         "$OFFLINE/counting-pixels/offline.json" "$OFFLINE/pouring-pixels/offline.json")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  offline_reports counting "tcn:$COUNTING_MODEL" pixels
  offline_reports pouring "tcn:$POURING_MODEL" pixels
  RESULTS=("${ROWS[@]}")
fi
figure confusion --results "${RESULTS[@]}" --out "$OUT"
