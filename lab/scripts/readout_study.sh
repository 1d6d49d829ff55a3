#!/usr/bin/env bash
# Issue #52, lever 1: read-out heads on the frozen trunks of the pouring models, on the
# 1600 training episodes of data/pouring-96-v4-2k (world version 4, 96 px), chosen on val,
# scored on test and test_ood. The maps are cached under $CACHE (about 2 GB a trunk) and
# reused; the results land in lab/results/2026-12-25-readout/<trunk><SUFFIX>/.
#   lab/scripts/readout_study.sh [EXTRA phasebench readout FLAGS]
#   SUFFIX=-floor095 lab/scripts/readout_study.sh --best-min-voc 0.95
#   TRUNKS="models/tcn-pouring-96-v4" SUFFIX=-probe lab/scripts/readout_study.sh --objective phase-regression
set -euo pipefail
cd "$(dirname "$0")/../.."
PB=${PB:-phasebench}
CACHE=${CACHE:-$HOME/.cache/phasebench-readout}
DATA=${DATA:-data/pouring-96-v4-2k}
OUT=lab/results/2026-12-25-readout
SUFFIX=${SUFFIX:-}
TRUNKS=${TRUNKS:-models/tcn-pouring-96-v4 runs/pour-v4-96-2k-sup-3600 models/tcn-gn-pouring-96-v4}
for trunk in $TRUNKS; do
  name=$(basename "$trunk")
  [ -d "$trunk" ] || { echo "skipping $trunk: not here (train it with its lab/configs file)"; continue; }
  "$PB" readout --run "$trunk" --data "$DATA" --out "$CACHE/$name" --force "$@"
  mkdir -p "$OUT/$name$SUFFIX"
  cp "$CACHE/$name"/{results.json,results.md,curves.csv} "$OUT/$name$SUFFIX/"
done
