#!/usr/bin/env bash
# Validation learning curves per negative sampler (the paper's learning-curve figure, and the
# sampler comparison it left open): the recorded pouring experiments of docs/experiments/
# (random, adjacent, curriculum, mixed; seed 1). FROM_SCRATCH=1 retrains them from their
# configs (configs/experiments/, hours on a CPU; needs their datasets, see docs/experiments/README.md).
cd "$(dirname "$0")/../.." && source scripts/figures/common.sh
RUNS=(pour-random-s1 pour-adjacent-s1 pour-curriculum-s1 pour-mixed-s1)
METRICS=()
for r in "${RUNS[@]}"; do
  if [ "${FROM_SCRATCH:-0}" = 1 ]; then
    phasebench train --config "configs/experiments/$r.toml" --out "$WORK/runs/$r" --force
    METRICS+=("$WORK/runs/$r/metrics.csv")
  else
    METRICS+=("docs/experiments/$r.csv")
  fi
done
figure learning-curves --metrics "${METRICS[@]}" --out "$OUT"
