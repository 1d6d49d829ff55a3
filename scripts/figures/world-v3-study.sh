#!/usr/bin/env bash
# Issue #21's learnability study in one figure: validation reference-sequence 1-NN (robot view)
# per training step (48 images a step) for the same worlds seen through world version 2's and
# version 3's cameras, the supervised ceiling (phase-regression) and the TCN (random negatives),
# both tasks, and the supervised ceilings at 96 px. Drawn from the curves recorded in docs/experiments/ into
# docs/experiments/world-v3/ (the experiments' configs: configs/experiments/; rerun them with
# scripts/experiments_v3.sh).
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RUNS=(pour-sup-softmax pour-v3-sup pour-v3-96-sup pour-random-long pour-v3-random
      count-v2-sup-softmax count-v3-sup count-v3-96-sup count-v2-random-s1 count-v3-random)
METRICS=()
for r in "${RUNS[@]}"; do
  [ -f "docs/experiments/$r.csv" ] && METRICS+=("docs/experiments/$r.csv")
done
figure learning-curves --metrics "${METRICS[@]}" --out docs/experiments/world-v3
