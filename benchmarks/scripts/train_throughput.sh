#!/usr/bin/env bash
# Training throughput, phasebench vs PyTorch (issue #4): the paper's network, one step of 16
# triplets (48 images) with Adam, at 64x64 and 96x96, on the same threads, interleaved so that
# both see the same machine noise. Prints images/s per round and the median ratio.
#
#   benchmarks/scripts/train_throughput.sh [ROUNDS] [STEPS]
#
# Needs python3 with torch (CPU is enough: `pip install torch`). Same arithmetic on both sides:
# PyTorch's default init, FC bias, unit softmax temperature, float32, NCHW.
set -euo pipefail
ROUNDS=${1:-2}
STEPS=${2:-8}
THREADS=${THREADS:-$(nproc)}
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}
cargo build -q --bin phasebench
BIN=$CARGO_TARGET_DIR/debug/phasebench   # the dev profile optimizes at opt-level 3
python3 -c "import torch" 2>/dev/null || { echo "python3 with torch is required" >&2; exit 1; }
export RAYON_NUM_THREADS=$THREADS
results=$(mktemp)
for round in $(seq "$ROUNDS"); do
  for res in 64 96; do
    ours=$("$BIN" train-bench --resolution "$res" --steps "$STEPS" 2>/dev/null | sed -n 's/.*, \([0-9.]*\) images\/s$/\1/p')
    theirs=$(python3 benchmarks/pytorch/tcn_train_bench.py --resolution "$res" --threads "$THREADS" --steps "$STEPS" 2>/dev/null | sed -n 's/.*, \([0-9.]*\) images\/s$/\1/p')
    echo "round $round ${res}x${res}: phasebench $ours images/s, pytorch $theirs images/s"
    echo "$res $ours $theirs" >> "$results"
  done
done
python3 - "$results" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1])]
for res in ("64", "96"):
    ours = statistics.median(float(r[1]) for r in rows if r[0] == res)
    theirs = statistics.median(float(r[2]) for r in rows if r[0] == res)
    print(f"{res}x{res}: phasebench {ours:.1f} images/s, pytorch {theirs:.1f} images/s, ratio {ours / theirs:.2f}")
PY
rm -f "$results"
