#!/usr/bin/env bash
# The reference-sequence 1-NN confusion matrix (rows: true phase) of the reference models on
# their held-out test split, beside the pixels baseline on the same split (world version 3).
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS=($COUNTING_MODEL/offline-test.json $POURING_MODEL/offline-test.json \
         $CACHED/offline/counting-pixels.json $CACHED/offline/pouring-pixels.json)
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  phasebench datagen --task counting --episodes 40 --resolution 64 --seed 1301 --world-version 3 --out "$WORK/data-counting" --force
  phasebench datagen --task pouring --episodes 40 --resolution 64 --seed 1302 --world-version 3 --out "$WORK/data-pouring" --force
  offline_reports counting "$WORK/data-counting"
  offline_reports pouring "$WORK/data-pouring"
  RESULTS=("$WORK")
fi
figure confusion --results "${RESULTS[@]}" --out "$OUT"
