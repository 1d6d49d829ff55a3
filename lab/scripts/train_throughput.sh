#!/usr/bin/env bash
# Training and inference throughput, phasebench vs PyTorch (issues #4, #13): the paper's
# network at 64x64 and 96x96, on the same threads, interleaved so that both see the same
# machine noise. Training: one step of 16 triplets (48 images) with Adam. Inference: the
# forward pass alone (no autodiff graph, `torch.no_grad()`), images/s at batch 64 and the
# latency of one image. Prints each round and the median ratios.
#
#   lab/scripts/train_throughput.sh [ROUNDS] [STEPS]
#   PROFILE=release lab/scripts/train_throughput.sh     # the release binary
#   PROFILE=both lab/scripts/train_throughput.sh        # dev and release, interleaved
#   COMPARE_GEMM=1 PROFILE=release lab/scripts/...      # also with the direct kernels off
#   ARMS="before:/tmp/train_bench-old" lab/scripts/...  # also another build, interleaved
#
# PROFILE=dev (the default) measures what `cargo run -- train` and the tests get. Needs python3
# with torch (CPU is enough: `pip install torch`). Same arithmetic on both sides: PyTorch's
# default init, FC bias, unit softmax temperature, float32, NCHW. PHASEBENCH_KERNELS=avx2 or
# portable measures another instruction set of the direct convolution kernels.
set -euo pipefail
ROUNDS=${1:-2}
STEPS=${2:-8}
THREADS=${THREADS:-$(nproc)}
PROFILE=${PROFILE:-dev}
cd "$(dirname "$0")/../.."
export CARGO_TARGET_DIR=${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}
# The benchmark binary is `train/examples/train_bench.rs` (what `phasebench train-bench` runs,
# without the renderer and rerun): a release build of it takes minutes, not half an hour.
build() { cargo build -q "$@" -p phasebench-train --example train_bench; }
case "$PROFILE" in
  dev) build; bins=("dev:$CARGO_TARGET_DIR/debug/examples/train_bench") ;;
  release) build --release; bins=("release:$CARGO_TARGET_DIR/release/examples/train_bench") ;;
  both)
    build; build --release
    bins=("dev:$CARGO_TARGET_DIR/debug/examples/train_bench" "release:$CARGO_TARGET_DIR/release/examples/train_bench") ;;
  *) echo "PROFILE must be dev, release or both, got $PROFILE" >&2; exit 2 ;;
esac
arms=("${bins[@]}")
# ARMS="before:/path/to/train_bench ..." adds other builds (e.g. of another commit) to the rounds.
for entry in ${ARMS:-}; do arms+=("$entry"); done
if [ "${COMPARE_GEMM:-0}" = 1 ]; then
  for entry in "${bins[@]}"; do arms+=("${entry%%:*}+gemm:${entry#*:}"); done
fi
python3 -c "import torch" 2>/dev/null || { echo "python3 with torch is required" >&2; exit 1; }
export RAYON_NUM_THREADS=$THREADS
results=$(mktemp)
trap 'rm -f "$results"' EXIT
num='[0-9.]*'
for round in $(seq "$ROUNDS"); do
  for res in 64 96; do
    for entry in "${arms[@]}"; do
      name=${entry%%:*}; bin=${entry#*:}
      kernels=()
      if [[ $name == *+gemm ]]; then kernels=(env PHASEBENCH_KERNELS=gemm); fi
      line=$("${kernels[@]}" "$bin" "$res" --steps "$STEPS" 2>/dev/null)
      ours=$(sed -n "s/.*, \($num\) images\/s$/\1/p" <<<"$line")
      line=$("${kernels[@]}" "$bin" --inference "$res" --steps "$STEPS" 2>/dev/null)
      inf=$(sed -n "s/.*ms, \($num\) images\/s; batch 1 \($num\) ms$/\1 \2/p" <<<"$line")
      echo "round $round ${res}x${res}: phasebench ($name) train $ours images/s; inference $inf (images/s at 64, ms at 1)"
      echo "$name $res train $ours" >> "$results"
      echo "$name $res infer $inf" >> "$results"
    done
    line=$(python3 lab/pytorch/tcn_train_bench.py --resolution "$res" --threads "$THREADS" --steps "$STEPS" 2>/dev/null)
    theirs=$(sed -n "s/.*, \($num\) images\/s$/\1/p" <<<"$line")
    line=$(python3 lab/pytorch/tcn_train_bench.py --inference --resolution "$res" --threads "$THREADS" --steps "$STEPS" 2>/dev/null)
    inf=$(sed -n "s/.*ms, \($num\) images\/s; batch 1 \($num\) ms$/\1 \2/p" <<<"$line")
    echo "round $round ${res}x${res}: pytorch train $theirs images/s; inference $inf (images/s at 64, ms at 1)"
    echo "pytorch $res train $theirs" >> "$results"
    echo "pytorch $res infer $inf" >> "$results"
  done
done
python3 - "$results" <<'PY'
import statistics, sys
rows = [line.split() for line in open(sys.argv[1])]
def med(name, res, kind, col=3):
    return statistics.median(float(r[col]) for r in rows if r[:3] == [name, res, kind])
names = sorted({r[0] for r in rows if r[0] != "pytorch"})
print("| build | size | train images/s (ratio) | inference images/s, batch 64 (ratio) | batch-1 latency ms (ratio) |")
print("|---|---|---|---|---|")
for res in ("64", "96"):
    pt = (med("pytorch", res, "train"), med("pytorch", res, "infer"), med("pytorch", res, "infer", 4))
    print(f"| pytorch | {res} | {pt[0]:.1f} | {pt[1]:.1f} | {pt[2]:.2f} |")
    for n in names:
        ours = (med(n, res, "train"), med(n, res, "infer"), med(n, res, "infer", 4))
        print(f"| phasebench {n} | {res} | {ours[0]:.1f} ({ours[0] / pt[0]:.2f}x) | {ours[1]:.1f} ({ours[1] / pt[1]:.2f}x) | {ours[2]:.2f} ({pt[2] / ours[2]:.2f}x faster) |")
PY
