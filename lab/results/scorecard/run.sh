#!/usr/bin/env bash
# The scorecard of the shipped reference models on the current suites (the paper's claims
# checked on held-out results): the committed closed-loop rows of the 96 px suites (and the
# 64 px version-4 pouring suites beside them), every shipped model's offline reports, into
# this directory. From the repository root: lab/results/scorecard/run.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
cargo run --quiet --locked -- scorecard --force --out lab/results/scorecard --results \
  lab/results/2026-12-18-counting-96 lab/results/2026-12-17-world-v4 \
  lab/results/2026-12-22-figures-96/suites lab/results/2026-12-22-pouring-cycle2 \
  models
