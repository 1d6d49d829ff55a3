# Shared by the figure scripts (sourced, from the repository root). Each script draws one figure
# into docs/figures/ (PNG and SVG) from cached results committed under lab/results/,
# lab/experiments/ and models/; FROM_SCRATCH=1 first reruns what the figure is drawn from
# (the closed-loop suites, the offline metrics) into $WORK (default out/figures-work) and draws
# from that instead.
set -euo pipefail
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}"
OUT="${OUT:-docs/figures}"
WORK="${WORK:-out/figures-work}"
# The shipped 96 px reference models these figures show (issue #21, 2026-12-20 to 2026-12-22): the TCNs the
# closed-loop tables lead with (the paper-gn variant), the paper's network beside them, and the
# supervised ceilings. The 64 px version-3 figures are in git history before 2026-12-22.
COUNTING_MODEL="models/tcn-gn-counting-96-v3-cycle2"
POURING_MODEL="models/tcn-gn-pouring-96-v4"
COUNTING_PAPER="models/tcn-counting-96-v3"
POURING_PAPER="models/tcn-pouring-96-v4"
COUNTING_CEILING="models/sup-counting-96-v3"
POURING_CEILING="lab/results/2026-12-17-world-v4/runs/pour-v4-96-2k-sup-2400"
# Their committed closed-loop rows, one directory per (suite, embedder).
C96=lab/results/2026-12-18-counting-96/suites
P96=lab/results/2026-12-17-world-v4/suites
F96=lab/results/2026-12-22-figures-96/suites
COUNTING_ROWS=("$C96"/counting-96-v1-{oracle,pixels,random-init,supervised-10k,tcn-96,tcn-gn-96-cycle2})
COUNTING_OOD_ROWS=("$F96"/counting-ood-96-v1-{oracle,pixels,supervised-10k,tcn-96,tcn-gn-96-cycle2})
POURING_ROWS=("$F96"/pouring-96-v1-{oracle,pixels,random-init}
              "$P96"/pouring-96-v1-{supervised-2k-2400,tcn-pouring-96-v4,tcn-gn-pouring-96-v4})
TILTED_ROWS=("$F96"/pouring-tilted-96-v1-{supervised-2k-2400,tcn-pouring-96-v4,tcn-gn-pouring-96-v4})
# The pixels baseline's offline reports on the same test episodes as the models' own.
OFFLINE=lab/results/2026-12-22-figures-96/offline
# FROM_SCRATCH=1: the embedders of those rows, per suite.
COUNTING_EMBEDDERS=(oracle pixels random-init "tcn:$COUNTING_CEILING" "tcn:$COUNTING_PAPER" "tcn:$COUNTING_MODEL")
COUNTING_OOD_EMBEDDERS=(oracle pixels "tcn:$COUNTING_CEILING" "tcn:$COUNTING_PAPER" "tcn:$COUNTING_MODEL")
POURING_EMBEDDERS=(oracle pixels random-init "tcn:$POURING_CEILING" "tcn:$POURING_PAPER" "tcn:$POURING_MODEL")
TILTED_EMBEDDERS=("tcn:$POURING_CEILING" "tcn:$POURING_PAPER" "tcn:$POURING_MODEL")
phasebench() { cargo run --quiet --locked -- "$@"; }
# figure: always redraw (these scripts exist to regenerate docs/figures).
figure() { phasebench figure "$@" --force; }

# FROM_SCRATCH=1: what a script reran, for it to draw from (not all of $WORK, which holds the
# rows of every script run before it). Each row's directory is named by its suite or split and
# embedder, and a complete one is kept (the same inputs give the same rows; delete $WORK to
# rerun everything).
ROWS=()
slug() { local s=$1; echo "${s//[^A-Za-z0-9._-]/_}"; }

# eval_suites SUITE EMBEDDER...: the full suite for each embedder into $WORK/suites/SUITE-<embedder>.
eval_suites() {
  local suite=$1; shift
  for e in "$@"; do
    local out="$WORK/suites/$suite-$(slug "$e")"
    [ -f "$out/results.parquet" ] || phasebench eval run --suite "$suite" --embedder "$e" --out "$out" --force
    ROWS+=("$out")
  done
}

# small_data TASK: a 40-episode 96 px dataset of TASK's world version in $WORK/data-TASK (the
# held-out episodes FROM_SCRATCH scores offline, in place of the committed datasets' test split).
small_data() {
  local task=$1 seed=1301 world=3
  [ "$task" = pouring ] && seed=1302 && world=4
  [ -f "$WORK/data-$task/manifest.json" ] && return
  phasebench datagen --task "$task" --episodes 40 --resolution 96 --seed "$seed" --world-version "$world" \
    --out "$WORK/data-$task" --force
}

# offline_reports TASK EMBEDDER...: offline metrics on the test split of $WORK/data-TASK
# (small_data) into $WORK/offline/TASK-<embedder>.
offline_reports() {
  local task=$1; shift
  small_data "$task"
  for e in "$@"; do
    local out="$WORK/offline/$task-$(slug "$e")"
    [ -f "$out/offline.json" ] || phasebench eval offline --data "$WORK/data-$task" --split test --embedder "$e" --out "$out" --force
    ROWS+=("$out")
  done
}
