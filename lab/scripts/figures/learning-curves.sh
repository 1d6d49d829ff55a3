#!/usr/bin/env bash
# Validation learning curves per negative sampler (the paper's learning-curve figure, and the
# sampler comparison it left open): the recorded pouring experiments of lab/experiments/
# (random, adjacent, curriculum, mixed; seed 1). FROM_SCRATCH=1 retrains them from their
# configs (lab/configs/, hours on a CPU; needs their datasets, see lab/experiments/README.md).
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
RUNS=(pour-random-s1 pour-adjacent-s1 pour-curriculum-s1 pour-mixed-s1)
METRICS=()
for r in "${RUNS[@]}"; do
  if [ "${FROM_SCRATCH:-0}" = 1 ]; then
    phasebench train --config "lab/configs/$r.toml" --out "$WORK/runs/$r" --force
    METRICS+=("$WORK/runs/$r/metrics.csv")
  else
    METRICS+=("lab/experiments/$r.csv")
  fi
done
figure learning-curves --metrics "${METRICS[@]}" --out "$OUT"
