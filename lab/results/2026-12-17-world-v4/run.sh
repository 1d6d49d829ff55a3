#!/usr/bin/env bash
# The closed-loop results of issue #21 on world version 4 (pouring only: version 4 changed the
# pouring physics): full pouring-v4 and pouring-tilted-v4 suites for the oracle, the baselines,
# the supervised ceiling and the reference TCN, into suites/<suite>-<name>/ here. Run from the
# repository root; the supervised ceiling (`runs/pour-v4-sup` of lab/scripts/experiments_v3.sh) is
# copied to runs/ here so that its rows can be re-run from a clean checkout.
# Usage: lab/results/2026-12-17-world-v4/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-17-world-v4
source lab/scripts/result_rows.sh
for e in oracle pixels random-init; do run pouring-v4 "$e" "$e"; done
run pouring-v4 tcn-pouring-64-v4 tcn:models/tcn-pouring-64-v4
run pouring-v4 supervised "tcn:$here/runs/pour-v4-sup"
run pouring-tilted-v4 tcn-pouring-64-v4 tcn:models/tcn-pouring-64-v4
run pouring-tilted-v4 supervised "tcn:$here/runs/pour-v4-sup"
# The version-3 reference TCN on version-4 worlds: what the new physics alone changes.
run pouring-v4 tcn-pouring-64-v3 tcn:models/tcn-pouring-64-v3
# pouring-v4 at 96 px: the 96 px reference TCN and supervised ceiling (runs/pour-v4-96-sup).
run pouring-96-v1 tcn-pouring-96-v4 tcn:models/tcn-pouring-96-v4
run pouring-96-v1 supervised "tcn:$here/runs/pour-v4-96-sup"
# 2026-12-17: the 96 px ceiling over 1200 steps instead of 600 (runs/pour-v4-96-sup-long).
run pouring-96-v1 supervised-long "tcn:$here/runs/pour-v4-96-sup-long"
# 2026-12-17: the same over 2400 steps (runs/pour-v4-96-sup-2400), and over 2400 steps on 1600
# training episodes instead of 320 (runs/pour-v4-96-2k-sup-2400, data/pouring-96-v4-2k).
run pouring-96-v1 supervised-2400 "tcn:$here/runs/pour-v4-96-sup-2400"
run pouring-96-v1 supervised-2k-2400 "tcn:$here/runs/pour-v4-96-2k-sup-2400"
# 2026-12-20: the first pouring TCN on the 1600 training episodes of data/pouring-96-v4-2k, the
# paper-gn variant with robot-view anchors (pour-v4-96-2k-random-gn, models/tcn-gn-pouring-96-v4).
run pouring-96-v1 tcn-gn-pouring-96-v4 tcn:models/tcn-gn-pouring-96-v4
