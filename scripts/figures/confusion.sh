#!/usr/bin/env bash
# Reference-sequence 1-NN confusion on held-out test episodes: the shipped 96 px TCNs and pixels.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS=("$COUNTING_MODEL/offline-test.json" "$POURING_MODEL/offline-test.json" \
         "$OFFLINE/counting-pixels/offline.json" "$OFFLINE/pouring-pixels/offline.json")
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  for t in counting pouring; do small_data "$t"; offline_reports "$t" "$WORK/data-$t"; done
  RESULTS=("$WORK")
fi
figure confusion --results "${RESULTS[@]}" --out "$OUT"
