#!/usr/bin/env bash
# Issue #21, 2026-12-22: the shipped 96 px embedders' offline reports (format 5: with the
# reference-sequence 1-NN against the mean of 1, 2, 4, ... demonstrations; format 6, the counting
# models' and the 2026-12-22 pouring model's, adds queries averaged over 2, 3 and 4 views) on the
# datasets they were scored on, into lab/experiments/mean-reference/<name>/offline-<split>.json.
# Usage: lab/experiments/mean-reference/run.sh [PHASEBENCH]   (run from the repository root)
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/experiments/mean-reference
score() { # name embedder data
  for s in val test test_ood; do
    [ -f "$here/$1/offline-$s.json" ] && continue
    "$pb" eval offline --embedder "$2" --data "$3" --split "$s" --out "$here/$1/offline-$s" --force > /dev/null
    mv "$here/$1/offline-$s/offline.json" "$here/$1/offline-$s.json" && rmdir "$here/$1/offline-$s"
  done
}
score tcn-gn-pouring-96-v4 tcn:models/tcn-gn-pouring-96-v4 data/pouring-96-v4-2k
score tcn-pouring-96-v4 tcn:models/tcn-pouring-96-v4 data/pouring-96-v4-2k
score sup-pouring-96-v4-2k tcn:lab/results/2026-12-17-world-v4/runs/pour-v4-96-2k-sup-2400 data/pouring-96-v4-2k
score tcn-gn-counting-96-v3-cycle2 tcn:models/tcn-gn-counting-96-v3-cycle2 data/counting-96-v3-3k
score tcn-counting-96-v3 tcn:models/tcn-counting-96-v3 data/counting-96-v3-3k
score sup-counting-96-v3 tcn:models/sup-counting-96-v3 data/counting-96-v3-3k
score tcn-gn-pouring-96-v4-cycle2 tcn:models/tcn-gn-pouring-96-v4-cycle2 data/pouring-96-v4-2k
