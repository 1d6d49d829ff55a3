#!/usr/bin/env bash
# Issue #21, 2026-12-22: the rows the paper's figures need for the 96 px reference models that
# are not in the earlier results directories: the baselines on pouring-96-v1, and the
# out-of-distribution (counting-ood-96-v1) and tilted (pouring-tilted-96-v1) suites for the
# shipped TCNs and the supervised ceilings. The figures read these with the rows of
# ../2026-12-18-counting-96 and ../2026-12-17-world-v4 (lab/scripts/figures/common.sh).
# Rows into suites/<suite>-<name>/ here. Run from the repository root.
# Usage: lab/results/2026-12-22-figures-96/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-22-figures-96
source lab/scripts/result_rows.sh
ceiling_pour=lab/results/2026-12-17-world-v4/runs/pour-v4-96-2k-sup-2400
for e in oracle pixels random-init; do run pouring-96-v1 "$e" "$e"; done
run pouring-tilted-96-v1 tcn-gn-pouring-96-v4 tcn:models/tcn-gn-pouring-96-v4
run pouring-tilted-96-v1 supervised-2k-2400 "tcn:$ceiling_pour"
for e in oracle pixels; do run counting-ood-96-v1 "$e" "$e"; done
run counting-ood-96-v1 tcn-gn-96-cycle2 tcn:models/tcn-gn-counting-96-v3-cycle2
run counting-ood-96-v1 supervised-10k tcn:models/sup-counting-96-v3
# The paper's network beside the paper-gn variant the TCN rows lead with.
run pouring-tilted-96-v1 tcn-pouring-96-v4 tcn:models/tcn-pouring-96-v4
run counting-ood-96-v1 tcn-96 tcn:models/tcn-counting-96-v3
# The pixels baseline offline on the test episodes of the 96 px datasets (the confusion figure).
mkdir -p "$here/offline"
for t in counting:data/counting-96-v3-3k pouring:data/pouring-96-v4-2k; do
  out="$here/offline/${t%%:*}-pixels"
  [ -f "$out/offline.json" ] && continue
  "$pb" eval offline --data "${t#*:}" --split test --embedder pixels --out "$out" --force
done
