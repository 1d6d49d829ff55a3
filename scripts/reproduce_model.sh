#!/usr/bin/env bash
# Retrains a reference model from its shipped config and compares the learning curve with the
# shipped metrics.csv (issue #12). Training is deterministic and thread-count independent, so
# every validation column should match exactly; times differ.
#
#   scripts/reproduce_model.sh models/NAME DATA [RUN]
#
# DATA is the dataset the card's datagen command makes (generated once, reused). RUN defaults
# to a temporary directory. EPOCHS=N stops the retraining after its first N epochs and compares
# those (the schedule is the shipped one, so they are the shipped run's first N).
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:?models/NAME}; data=${2:?dataset directory}
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
cargo build -q --locked
run=${3:-$(mktemp -d)/run}
train=("$CARGO_TARGET_DIR/debug/phasebench" train --config "$model/config.toml" --data "$data" --out "$run")
if [ -n "${EPOCHS:-}" ]; then
  "${train[@]}" &
  pid=$!
  # metrics.csv: a header, epoch 0 (before any step), then one row per epoch.
  until [ "$(wc -l < "$run/metrics.csv" 2>/dev/null || echo 0)" -ge $((EPOCHS + 2)) ]; do
    kill -0 "$pid" 2>/dev/null || { wait "$pid"; break; }
    sleep 5
  done
  kill "$pid" 2>/dev/null || true
  wait "$pid" 2>/dev/null || true
else
  "${train[@]}"
fi
python3 - "$model/metrics.csv" "$run/metrics.csv" "${EPOCHS:+partial}" <<'PY'
import csv, sys
a, b = (list(csv.DictReader(open(p))) for p in sys.argv[1:3])
if len(sys.argv) > 3 and sys.argv[3] == "partial":
    a = a[: len(b)]
cols = ["epoch", "steps", "train_loss", "val_loss", "val_violation_rate", "val_nn_accuracy",
        "val_ref_accuracy", "val_ref_phase_error"]
bad = [(r["epoch"], c, r[c], s[c]) for r, s in zip(a, b) for c in cols if r[c] != s[c]]
# A shipped run stopped before its schedule's end (its card says so) is compared on its epochs:
# the schedule fixes every epoch's learning rate, so the retraining's first epochs are its.
if len(a) > len(b) or bad:
    sys.exit(f"differs from the shipped curve: {len(a)} vs {len(b)} epochs; {bad[:5]}")
more = f" (the retraining ran on to epoch {len(b) - 1})" if len(b) > len(a) else ""
print(f"reproduced: {len(a)} epochs, every validation column identical{more}")
PY
