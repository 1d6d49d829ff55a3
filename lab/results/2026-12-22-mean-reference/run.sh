#!/usr/bin/env bash
# Issue #21, 2026-12-22: the closed loop against references averaged over demonstrations. The
# suites counting-96-mean-v1 and pouring-96-mean-v1 are counting-96-v1's and pouring-96-v1's
# trials (the same worlds, goals and ten reference episodes) with each trial's reference the
# per-phase mean of the ten reference episodes' embeddings; their single-demonstration rows are
# in ../2026-12-18-counting-96 and ../2026-12-17-world-v4. Rows into suites/<suite>-<name>/ here.
# Run from the repository root.
# Usage: lab/results/2026-12-22-mean-reference/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-22-mean-reference
source lab/scripts/result_rows.sh
# The shipped 96 px TCNs and supervised ceilings.
run pouring-96-mean-v1 tcn-gn-pouring-96-v4 tcn:models/tcn-gn-pouring-96-v4
run counting-96-mean-v1 tcn-gn-96-cycle2 "tcn:models/tcn-gn-counting-96-v3-cycle2"
run pouring-96-mean-v1 supervised-2k-2400 "tcn:lab/results/2026-12-17-world-v4/runs/pour-v4-96-2k-sup-2400"
run counting-96-mean-v1 supervised-10k "tcn:models/sup-counting-96-v3"
run pouring-96-mean-v1 tcn-pouring-96-v4 tcn:models/tcn-pouring-96-v4
run counting-96-mean-v1 tcn-96 "tcn:models/tcn-counting-96-v3"
# The baselines on the same suites (random-init was not run: time ran out first).
for e in oracle pixels; do
  run counting-96-mean-v1 "$e" "$e"
  run pouring-96-mean-v1 "$e" "$e"
done
