#!/usr/bin/env bash
# Distance to the goal frame along rollouts (counting-v3, pouring-v3: relative to the first
# step) and along held-out reference sequences (the reference models' offline reports), mean ± 2σ.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS=("$CACHED/suites/counting-v3-tcn-counting-64-v3" "$CACHED/suites/counting-v3-pixels" \
         "$CACHED/suites/pouring-v3-tcn-pouring-64-v3" "$CACHED/suites/pouring-v3-pixels" \
         $COUNTING_MODEL/offline-test.json $POURING_MODEL/offline-test.json)
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-v3 pixels tcn:$COUNTING_MODEL
  eval_suites pouring-v3 pixels tcn:$POURING_MODEL
  phasebench datagen --task counting --episodes 40 --resolution 64 --seed 1301 --world-version 3 --out "$WORK/data-counting" --force
  phasebench datagen --task pouring --episodes 40 --resolution 64 --seed 1302 --world-version 3 --out "$WORK/data-pouring" --force
  for t in counting pouring; do
    model=$COUNTING_MODEL; [ "$t" = pouring ] && model=$POURING_MODEL
    phasebench eval offline --data "$WORK/data-$t" --split test --embedder "tcn:$model" --out "$WORK/offline-$t" --force
  done
  RESULTS=("$WORK")
fi
figure distance-to-go --results "${RESULTS[@]}" --out "$OUT"
