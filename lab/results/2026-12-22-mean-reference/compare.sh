#!/usr/bin/env bash
# The paired table of README.md: each mean-reference row against the same embedder's
# single-demonstration row on the same trials (`phasebench leaderboard compare`: the bootstrap
# resamples the trials within each goal, 2000 resamples, seed 0). Run from the repository root.
# Usage: lab/results/2026-12-22-mean-reference/compare.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
r=lab/results
here=$r/2026-12-22-mean-reference/suites
pairs=()
for name in supervised-10k tcn-96 tcn-gn-96-cycle2; do
  pairs+=("$r/2026-12-18-counting-96/suites/counting-96-v1-$name" "$here/counting-96-mean-v1-$name")
done
for name in supervised-2k-2400 tcn-pouring-96-v4 tcn-gn-pouring-96-v4; do
  pairs+=("$r/2026-12-17-world-v4/suites/pouring-96-v1-$name" "$here/pouring-96-mean-v1-$name")
done
"$pb" leaderboard compare "${pairs[@]}"
