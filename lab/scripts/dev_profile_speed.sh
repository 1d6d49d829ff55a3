#!/usr/bin/env bash
# Does a build profile change cost speed? Two target directories built from the same sources
# with different profiles (issue #22: every dependency at opt-level 3 in dev, against only the
# hot crates), measured interleaved on the same machine: training throughput (the
# `train_bench` example: steps of 16 triplets at 64x64 with Adam) and closed-loop trials/s (a
# reduced counting-v2 suite with the shipped TCN: TASKS tasks per goal (default 3: 48 trials),
# start-up and reference embedding included).
#
#   lab/scripts/dev_profile_speed.sh A_TARGET_DIR B_TARGET_DIR [ROUNDS] [STEPS]
#
# Each target directory must hold debug/phasebench and debug/examples/train_bench, e.g.
#   cargo build -p phasebench --bin phasebench -p phasebench-train --example train_bench
#   CARGO_TARGET_DIR=/tmp/old cargo build ... --config 'profile.dev.package."*".opt-level=3'
# Needs a quiet machine: anything else running shifts both arms, but not equally.
set -euo pipefail
A=${1:?target directory A}
B=${2:?target directory B}
ROUNDS=${3:-3}
STEPS=${4:-8}
TASKS=${TASKS:-3}
cd "$(dirname "$0")/../.."
for t in "$A" "$B"; do
  for bin in debug/phasebench debug/examples/train_bench; do
    [ -x "$t/$bin" ] || { echo "missing $t/$bin" >&2; exit 2; }
  done
done
results=$(mktemp)
scratch=$(mktemp -d)
trap 'rm -rf "$results" "$scratch"' EXIT
num='[0-9.]*'
for round in $(seq "$ROUNDS"); do
  for arm in A B; do
    t=$A; [ "$arm" = B ] && t=$B
    line=$("$t/debug/examples/train_bench" 64 --steps "$STEPS" 2>/dev/null)
    train=$(sed -n "s/.*, \($num\) images\/s$/\1/p" <<<"$line")
    start=$(date +%s.%N)
    WGPU_BACKEND=gl "$t/debug/phasebench" eval run --suite counting-v2 \
      --embedder tcn:models/tcn-counting-64 --tasks-per-goal "$TASKS" \
      --out "$scratch/$arm-$round" --force > /dev/null 2>&1
    end=$(date +%s.%N)
    trials=$(python3 -c "import sys; print(f'{16 * $TASKS / ($end - $start):.3f}')")
    echo "round $round $arm: train $train images/s, closed loop $trials trials/s"
    echo "$arm $train $trials" >> "$results"
  done
done
python3 - "$results" "$A" "$B" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1])]
def med(arm, col):
    return statistics.median(float(r[col]) for r in rows if r[0] == arm)
a, b = (med("A", 1), med("A", 2)), (med("B", 1), med("B", 2))
print(f"| build | train images/s (64 px) | closed loop trials/s |")
print("|---|---|---|")
print(f"| A ({sys.argv[2]}) | {a[0]:.1f} | {a[1]:.3f} |")
print(f"| B ({sys.argv[3]}) | {b[0]:.1f} ({b[0] / a[0]:.2f}x) | {b[1]:.3f} ({b[1] / a[1]:.2f}x) |")
PY
