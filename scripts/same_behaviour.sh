#!/usr/bin/env bash
# Checks that two phasebench binaries behave alike where a refactor must not change anything
# (issue #22's "behaviour unchanged"): datagen shards and episode logs byte-identical for both
# tasks and both world versions, and training curves identical (every metrics.csv column but
# the wall-clock ones) for the supervised ceiling, drawn triplets, mined triplets and n-pairs.
# Usage: scripts/same_behaviour.sh OLD_BINARY NEW_BINARY [WORK_DIR]   (a few minutes on 2 cores)
set -euo pipefail
old="$1" new="$2" work="${3:-$(mktemp -d)}"
mkdir -p "$work"
fail=0
log() { echo "== $*"; }

# Datagen: everything but the metadata that names the build (info.json's provenance, and the
# manifest and card that hash or print it). Where the two binaries write different format
# versions, scripts/same_data.py compares the shards' rows and the logs' messages instead.
# Both binaries must render alike: WGPU_BACKEND=gl for binaries older than render::adapter_rank
# on a machine with lavapipe installed.
for spec in "counting 2" "counting 3" "pouring 2" "pouring 3"; do
  set -- $spec
  for bin in old new; do
    "${!bin}" datagen --task "$1" --episodes 4 --ood-episodes 1 --resolution 32 --seed 11 \
      --world-version "$2" --out "$work/$1-v$2-$bin" --force > /dev/null
  done
  a=$(cd "$work/$1-v$2-old" && find . -type f \( -name '*.parquet' -o -name '*.mcap' -o -name stats.json \) -print0 | sort -z | xargs -0 sha256sum)
  b=$(cd "$work/$1-v$2-new" && find . -type f \( -name '*.parquet' -o -name '*.mcap' -o -name stats.json \) -print0 | sort -z | xargs -0 sha256sum)
  files=$(wc -l <<<"$a")
  if [ "$a" == "$b" ]; then log "datagen $1 v$2: $files files byte-identical"
  elif same=$(python3 scripts/same_data.py "$work/$1-v$2-old" "$work/$1-v$2-new"); then
    # Writers of two format versions: the bytes differ where the version is written.
    log "datagen $1 v$2: $same"
  else log "datagen $1 v$2: DIFFERENT ($same)"; diff <(echo "$a") <(echo "$b") | head; fail=1; fi
done

# Training: a 64 px counting set, each objective family for 2 epochs of 5 steps.
"$old" datagen --task counting --episodes 10 --ood-episodes 0 --val-fraction 0.2 \
  --resolution 64 --seed 12 --out "$work/train-data" --force > /dev/null
strip() { cut -d, -f1-8,11- "$1"; }  # drop images_per_s and epoch_s (columns 9, 10)
for variant in "random triplet --augment" "semi-hard triplet" "npairs triplet" "random phase-regression"; do
  set -- $variant
  name="$1-$2${3:+-augment}"
  for bin in old new; do
    "${!bin}" train --data "$work/train-data" --sampler "$1" --objective "$2" ${3:-} --epochs 2 \
      --steps-per-epoch 5 --batch 4 --seed 3 --out "$work/run-$name-$bin" --force > /dev/null 2>&1
  done
  if diff <(strip "$work/run-$name-old/metrics.csv") <(strip "$work/run-$name-new/metrics.csv") > /dev/null; then
    log "train $name: curves identical ($(($(wc -l < "$work/run-$name-new/metrics.csv") - 1)) rows)"
  else
    log "train $name: curves DIFFER"; diff <(strip "$work/run-$name-old/metrics.csv") <(strip "$work/run-$name-new/metrics.csv") | head; fail=1
  fi
done
exit "$fail"
