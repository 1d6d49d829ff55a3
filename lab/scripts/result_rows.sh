# Sourced by the run.sh of a results directory (lab/results/*/run.sh): `run SUITE NAME
# EMBEDDER` runs one full suite into $here/suites/SUITE-NAME/ with the phasebench binary $pb,
# skipping a row whose results.parquet exists and resuming an interrupted one.
run() { # suite name embedder
  local out="$here/suites/$1-$2"
  [ -f "$out/results.parquet" ] && return
  # An interrupted row continues from its staging file (refused if the build or machine differs:
  # then delete it).
  local resume=(); [ -f "$out/results.partial.jsonl" ] && resume=(--resume)
  echo "== $(date -u +%H:%M:%S) $1 $3"
  /usr/bin/time -f "wall %E" "$pb" eval run --suite "$1" --embedder "$3" --out "$out" "${resume[@]}" 2>&1 | tail -2
}
