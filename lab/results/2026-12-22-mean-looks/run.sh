#!/usr/bin/env bash
# Issue #21, 2026-12-22: the closed loop with queries averaged over four looks. The suite
# counting-96-mean-looks-v1 is counting-96-mean-v1's trials (the same worlds, goals and
# ten-demonstration mean references; its rows are in ../2026-12-22-mean-reference) with the
# robot looking from four viewpoints before each decision. Rows into suites/<suite>-<name>/ here.
# Run from the repository root.
# Usage: lab/results/2026-12-22-mean-looks/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-22-mean-looks
source lab/scripts/result_rows.sh
# The shipped 96 px counting ceiling and the counting TCN (the paper network's tcn-96 and the
# baselines were not run: 2026-12-22's CPU went to a training beside them).
run counting-96-mean-looks-v1 supervised-10k "tcn:models/sup-counting-96-v3"
run counting-96-mean-looks-v1 tcn-gn-96-cycle2 "tcn:models/tcn-gn-counting-96-v3-cycle2"
