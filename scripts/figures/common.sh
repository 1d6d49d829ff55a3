# Shared by the figure scripts (sourced, from the repository root). Each script draws one figure
# into docs/figures/ (PNG and SVG) from cached results committed under benchmarks/results/,
# docs/experiments/ and models/; FROM_SCRATCH=1 first reruns what the figure is drawn from
# (the closed-loop suites, the offline metrics) into $WORK (default out/figures-work) and draws
# from that instead.
set -euo pipefail
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
OUT="${OUT:-docs/figures}"
WORK="${WORK:-out/figures-work}"
# The world-version-3 results of issue #21 (the v2 ones stay in benchmarks/results/2026-12-14-world-v2).
CACHED="benchmarks/results/2026-12-16-world-v3"
# The shipped reference models these figures show.
COUNTING_MODEL="models/tcn-counting-64-v3"
POURING_MODEL="models/tcn-pouring-64-v3"
phasebench() { cargo run --quiet --locked -- "$@"; }
# figure: always redraw (these scripts exist to regenerate docs/figures).
figure() { phasebench figure "$@" --force; }

# eval_suites SUITE EMBEDDER...: runs the full suite for each embedder into $WORK/SUITE-<n>.
eval_suites() {
  local suite=$1; shift
  local i=0
  for e in "$@"; do
    phasebench eval run --suite "$suite" --embedder "$e" --out "$WORK/$suite-$i" --force
    i=$((i + 1))
  done
}

# offline_reports TASK DATA: offline metrics of the reference model and the baselines on the
# test split of dataset DATA, into $WORK/offline-TASK-<n>.
offline_reports() {
  local task=$1 data=$2 i=0
  local model=$COUNTING_MODEL
  [ "$task" = pouring ] && model=$POURING_MODEL
  for e in oracle pixels random-init "tcn:$model"; do
    phasebench eval offline --data "$data" --split test --embedder "$e" --out "$WORK/offline-$task-$i" --force
    i=$((i + 1))
  done
}
