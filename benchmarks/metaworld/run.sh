#!/usr/bin/env bash
# A benchmark on data phasebench did not write (issue #51): Meta-World's scripted experts
# (metaworld 3.1.2 over MuJoCo 3.3) on three MT1 tasks, three cameras, recorded through
# LeRobot 0.4.4's own LeRobotDataset writer as LeRobot records by default (AV1 video); a
# phasebench TCN trained per task and one across the tasks (`train --data lerobot:DIR`, the
# seeded train / val / test rule); held-out test episodes scored by the TCN, pixels and
# random-init (VOC, alignment tau); `progress` timed; and LeRobot's RABCWeights loading each
# progress file. Heavy (a venv of LeRobot and PyTorch, ~3 GB; ~1 h on 2 cores): never CI.
#
# Usage: benchmarks/metaworld/run.sh [OUT]   (default lab/results/metaworld-lerobot)
# Env: PHASEBENCH (default $CARGO_TARGET_DIR/debug/phasebench), VENV (default
#      ~/.cache/phasebench-lerobot-venv), WORK (datasets and runs; default
#      ~/.cache/phasebench-metaworld), TASKS, EPISODES (per task, default 50), ALL_EPISODES
#      (per task in the across-task dataset, default 20), EPOCHS (default 10, 100 steps each).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
repo="$here/../.."
pb="${PHASEBENCH:-${CARGO_TARGET_DIR:-$repo/target}/debug/phasebench}"
venv="${VENV:-$HOME/.cache/phasebench-lerobot-venv}"
work="${WORK:-$HOME/.cache/phasebench-metaworld}"
out="${1:-$repo/lab/results/metaworld-lerobot}"
tasks=(${TASKS:-drawer-open-v3 door-open-v3 window-open-v3})
episodes="${EPISODES:-50}"; all_episodes="${ALL_EPISODES:-20}"; epochs="${EPOCHS:-10}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import lerobot, metaworld" 2>/dev/null; then
  python3 -m venv "$venv"
  "$venv/bin/pip" install -q "lerobot==0.4.4" "metaworld==3.1.2"
fi
py="$venv/bin/python"
export MUJOCO_GL="${MUJOCO_GL:-egl}" HF_HUB_OFFLINE=1
mkdir -p "$work/data" "$work/runs" "$out"
log="$out/run.log"
: > "$log"
say() { echo "$*" | tee -a "$log"; }
say "# $(date -u +%F) phasebench $(git -C "$repo" rev-parse --short HEAD), lerobot $("$py" -c 'import lerobot; print(lerobot.__version__)'), metaworld 3.1.2, $(nproc) cores"

datasets=()
for t in "${tasks[@]}"; do
  [ -d "$work/data/$t" ] || "$py" "$here/make_dataset.py" --tasks "$t" --episodes "$episodes" --out "$work/data/$t" | tail -1 | tee -a "$log"
  datasets+=("$t")
done
joined=$(IFS=,; echo "${tasks[*]}")
[ -d "$work/data/all" ] || "$py" "$here/make_dataset.py" --tasks "$joined" --episodes "$all_episodes" --out "$work/data/all" | tail -1 | tee -a "$log"
datasets+=(all)

for d in "${datasets[@]}"; do
  data="lerobot:$work/data/$d"
  run="$work/runs/$d"
  cmd=("$pb" train --data "$data" --sampler random --lr 0.0003 --lr-schedule cosine
       --epochs "$epochs" --steps-per-epoch 100 --seed 1 --out "$run" --force)
  say "\$ ${cmd[*]}"
  start=$(date +%s.%N)
  "${cmd[@]}" 2>&1 | grep -v "^\s*$" | tail -3 >> "$log"
  end=$(date +%s.%N)
  say "train $d: $(echo "$end - $start" | bc) s"
  cp "$run/metrics.csv" "$out/$d.metrics.csv"
  cp "$run/config.json" "$out/$d.config.json"
  for emb in "tcn:$run" pixels random-init; do
    name=$(echo "$emb" | sed 's#tcn:.*#tcn#')
    "$pb" eval offline --data "$data" --split test --camera corner --embedder "$emb" \
      --out "$work/offline/$d-$name" --force > /dev/null
    cp "$work/offline/$d-$name/offline.json" "$out/$d.$name.offline.json"
  done
  signals="$work/progress/$d.parquet"
  mkdir -p "$(dirname "$signals")"
  start=$(date +%s.%N)
  "$pb" progress --embedder "tcn:$run" --data "$data" --split test --camera corner --out "$signals" --force | tee -a "$log"
  end=$(date +%s.%N)
  say "progress $d: $(echo "$end - $start" | bc) s"
  "$py" "$here/rabc_check.py" "$signals" "$work/data/$d" 50 4 2>/dev/null | tee "$out/$d.rabc.json" | tee -a "$log"
done
"$py" "$here/summary.py" "$out" | tee "$out/summary.md"
