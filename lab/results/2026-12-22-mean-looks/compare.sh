#!/usr/bin/env bash
# The paired tables of README.md (`phasebench leaderboard compare`: the bootstrap resamples the
# trials within each goal, 2000 resamples, seed 0): each four-look row against the same
# embedder's one-look row with the same ten-demonstration references, then against its row on
# the paper's protocol (one demonstration, one look). Run from the repository root.
# Usage: lab/results/2026-12-22-mean-looks/compare.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
r=lab/results
pairs=()
for name in supervised-10k tcn-gn-96-cycle2; do
  looks="$r/2026-12-22-mean-looks/suites/counting-96-mean-looks-v1-$name"
  pairs+=("$r/2026-12-22-mean-reference/suites/counting-96-mean-v1-$name" "$looks")
  pairs+=("$r/2026-12-18-counting-96/suites/counting-96-v1-$name" "$looks")
done
"$pb" leaderboard compare "${pairs[@]}"
