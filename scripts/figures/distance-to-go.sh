#!/usr/bin/env bash
# Distance to the goal frame along rollouts (counting-v2, pouring-v2: relative to the first
# step) and along held-out reference sequences (the reference models' offline reports), mean ± 2σ.
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RESULTS=("$CACHED/suites/counting-v2-tcn-counting-64" "$CACHED/suites/counting-v2-pixels" \
         "$CACHED/suites/pouring-v2-tcn-pouring-64" "$CACHED/suites/pouring-v2-pixels" \
         models/tcn-counting-64/offline-test.json models/tcn-pouring-64/offline-test.json)
if [ "${FROM_SCRATCH:-0}" = 1 ]; then
  eval_suites counting-v2 pixels tcn:models/tcn-counting-64
  eval_suites pouring-v2 pixels tcn:models/tcn-pouring-64
  phasebench datagen --task counting --episodes 40 --resolution 64 --seed 1301 --world-version 2 --out "$WORK/data-counting" --force
  phasebench datagen --task pouring --episodes 40 --resolution 64 --seed 1302 --world-version 2 --out "$WORK/data-pouring" --force
  for t in counting pouring; do
    phasebench eval offline --data "$WORK/data-$t" --split test --embedder "tcn:models/tcn-$t-64" --out "$WORK/offline-$t" --force
  done
  RESULTS=("$WORK")
fi
figure distance-to-go --results "${RESULTS[@]}" --out "$OUT"
