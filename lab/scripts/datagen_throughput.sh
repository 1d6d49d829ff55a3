#!/usr/bin/env bash
# Generation throughput benchmark (issue #3): frames per second of `phasebench datagen` at 96x96
# for each task, including physics, rendering, PNG encoding and writing, and where the time goes.
# Not a test: run it by hand on a quiet machine.
#
#   lab/scripts/datagen_throughput.sh [episodes-counting] [episodes-pouring]
set -euo pipefail
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
cargo build -q --locked
bin="$CARGO_TARGET_DIR/debug/phasebench"   # dependencies are built with opt-level 3 in dev
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
nc=${1:-60}
np=${2:-20}
echo "machine: $(nproc) cores; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | xargs)"
for msaa in 4 1; do
  for spec in "counting $nc" "pouring $np"; do
    set -- $spec
    echo "== $1, $2 episodes, 96x96, msaa $msaa"
    "$bin" datagen --task "$1" --episodes "$2" --resolution 96 --msaa "$msaa" --seed 0 --out "$out/$1-$msaa" 2>&1
  done
done
