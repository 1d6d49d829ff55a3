#!/usr/bin/env bash
# The paired table of README.md (`phasebench leaderboard compare`, 2000 resamples within goals,
# seed 0): the second cycle against the first on the same trials, one demonstration and ten.
# Usage: lab/results/2026-12-22-pouring-cycle2/compare.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
r=lab/results
here=$r/2026-12-22-pouring-cycle2/suites
"$pb" leaderboard compare \
  "$r/2026-12-17-world-v4/suites/pouring-96-v1-tcn-gn-pouring-96-v4" "$here/pouring-96-v1-tcn-gn-pouring-96-v4-cycle2" \
  "$r/2026-12-22-mean-reference/suites/pouring-96-mean-v1-tcn-gn-pouring-96-v4" "$here/pouring-96-mean-v1-tcn-gn-pouring-96-v4-cycle2"
