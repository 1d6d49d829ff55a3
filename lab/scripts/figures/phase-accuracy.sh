#!/usr/bin/env bash
# Where along the task each embedder fails: reference-sequence 1-NN accuracy and mean |dphase|
# by true phase, from the shipped models' held-out test reports (counting: phase p leaves
# 15 - p objects, so the right end of each counting panel is the fewest objects).
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RESULTS=()
for m in sup-counting-96-v3 tcn-gn-counting-96-v3-cycle2 tcn-gn-counting-96-v3 tcn-counting-96-v3 tcn-counting-64-v3 tcc-counting-64-v3 tcn-gn-pouring-96-v4 tcn-pouring-96-v4 tcn-pouring-64-v4; do
  [ -f "models/$m/offline-test.json" ] && RESULTS+=("models/$m/offline-test.json")
done
figure phase-accuracy --results "${RESULTS[@]}" --out "$OUT"
