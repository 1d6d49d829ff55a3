#!/usr/bin/env bash
# The closed-loop results of issue #21 on world version 3: full v3 suites for the oracle, the
# baselines, the supervised ceiling and the reference TCNs, into suites/<suite>-<name>/ here.
# Run from the repository root after the runs of lab/scripts/experiments_v3.sh (the supervised
# ceilings are copied to runs/ here so that the rows can be re-run from a clean checkout).
# Usage: lab/results/2026-12-16-world-v3/run.sh [PHASEBENCH] [TASK...]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"; shift || true
here=lab/results/2026-12-16-world-v3
tasks=("${@:-pouring counting}")
source lab/scripts/result_rows.sh
for task in ${tasks[*]}; do
  case $task in
    pouring)
      for e in oracle pixels random-init; do run pouring-v3 "$e" "$e"; done
      run pouring-v3 tcn-pouring-64-v3 tcn:models/tcn-pouring-64-v3
      run pouring-v3 supervised "tcn:$here/runs/pour-v3-sup"
      run pouring-tilted-v3 tcn-pouring-64-v3 tcn:models/tcn-pouring-64-v3
      run pouring-tilted-v3 supervised "tcn:$here/runs/pour-v3-sup" ;;
    counting)
      for e in oracle pixels random-init; do run counting-v3 "$e" "$e"; done
      run counting-v3 tcn-counting-64-v3 tcn:models/tcn-counting-64-v3
      run counting-v3 supervised "tcn:$here/runs/count-v3-sup"
      run counting-v3 supervised-long "tcn:$here/runs/count-v3-sup-long"
      run counting-ood-v3 tcn-counting-64-v3 tcn:models/tcn-counting-64-v3
      # 2026-12-16: temporal cycle consistency warm-started from the TCN (issue #21).
      run counting-v3 tcc-counting-64-v3 tcn:models/tcc-counting-64-v3
      run counting-ood-v3 tcc-counting-64-v3 tcn:models/tcc-counting-64-v3
      # 2026-12-17: the supervised ceiling on 3040 training episodes (count-v3-3k-sup-long),
      # the 64 px comparator of the 96 px ceiling in ../2026-12-18-counting-96.
      run counting-v3 supervised-3k "tcn:$here/runs/count-v3-3k-sup-long" ;;
  esac
done
