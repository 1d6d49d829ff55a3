#!/usr/bin/env bash
# Every figure of docs/figures/, one script after the other.
set -euo pipefail
cd "$(dirname "$0")"
for f in count-error pouring-error pouring-tilted distance-to-go learning-curves confusion phase-accuracy embedders world-v3-study; do
  echo "== $f"; "./$f.sh"
done
