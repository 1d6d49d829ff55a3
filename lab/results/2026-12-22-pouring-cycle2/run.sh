#!/usr/bin/env bash
# Issue #21, 2026-12-22: the pouring TCN's second cosine cycle (models/tcn-gn-pouring-96-v4-cycle2)
# in closed loop on the paper's protocol (pouring-96-v1) and with ten-demonstration references
# (pouring-96-mean-v1); the first cycle's rows are in ../2026-12-17-world-v4 and
# ../2026-12-22-mean-reference. Rows into suites/<suite>-<name>/ here. Run from the repository root.
# Usage: lab/results/2026-12-22-pouring-cycle2/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-22-pouring-cycle2
source lab/scripts/result_rows.sh
run pouring-96-v1 tcn-gn-pouring-96-v4-cycle2 tcn:models/tcn-gn-pouring-96-v4-cycle2
run pouring-96-mean-v1 tcn-gn-pouring-96-v4-cycle2 tcn:models/tcn-gn-pouring-96-v4-cycle2
