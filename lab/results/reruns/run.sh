#!/usr/bin/env bash
# Spot re-runs of the committed closed-loop results (issue #24): N trials of every result file
# of the world-version-2, -3 and -4 suites and of the 96 px suites (the v1 suites are no longer
# shipped), re-run with the file's own embedder and recorded here as rerun-<file sha256>.json,
# which the leaderboard and the site show as each row's "re-run k/n agreed" mark. A record of a file that exists is kept
# (delete it to re-run). Usage, from the repository root:
#   lab/results/reruns/run.sh [PHASEBENCH] [N]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
n="${2:-16}"
here=lab/results/reruns
for f in lab/results/2026-12-14-world-v2/suites/*/results.parquet \
         lab/results/2026-12-16-world-v3/suites/*/results.parquet \
         lab/results/2026-12-1[78]-*/suites/*/results.parquet \
         lab/results/2026-12-22-*/suites/*/results.parquet; do
  [ -f "$here/rerun-$(sha256sum "$f" | cut -d' ' -f1).json" ] && continue
  echo "== $(date -u +%H:%M:%S) $f"
  "$pb" leaderboard verify "$f" --rerun "$n" --record "$here" | sed 's/^/   /' || true
done
