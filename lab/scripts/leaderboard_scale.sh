#!/usr/bin/env bash
# Leaderboard and site at scale (issue #24): FILES result files of 800 trials each (default
# 200), made from a committed full counting-v3 file by giving each copy its own embedder name
# (pyarrow rewrites the `embedder` column; every other column, outcomes and per-step records
# included, stays as run, so each copy passes every check a submission gets), then
# `phasebench leaderboard` and `phasebench site build` over all of them, each timed with its
# peak resident memory (/usr/bin/time -v, or GNU time's -f). Goal: each <= 60 s and <= 2 GB
# on the project's 2-core machine. A benchmark, not a test.
#
#   lab/scripts/leaderboard_scale.sh [FILES] [PHASEBENCH]
#
# Needs python3 with pyarrow. Writes under ${SCALE_DIR:-/tmp/phasebench-scale} (replaced).
set -euo pipefail
FILES=${1:-200}
cd "$(dirname "$0")/../.."
PB=${2:-${CARGO_TARGET_DIR:-$HOME/.cache/phasebench-target}/debug/phasebench}
DIR=${SCALE_DIR:-/tmp/phasebench-scale}
SRC=lab/results/2026-12-16-world-v3/suites/counting-v3-pixels/results.parquet
rm -rf "$DIR"
mkdir -p "$DIR/results"
python3 - "$SRC" "$DIR/results" "$FILES" <<'EOF'
import sys, pyarrow as pa, pyarrow.parquet as pq
src, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
t = pq.read_table(src)
i = t.schema.get_field_index("embedder")
for k in range(n):
    name = pa.array([f"external:submission-{k:03d}"] * t.num_rows, pa.string())
    pq.write_table(t.set_column(i, t.schema.field(i), name), f"{out}/results-{k:03d}.parquet",
                   compression="zstd")
print(f"{n} files of {t.num_rows} trials in {out}")
EOF
du -sh "$DIR/results"
measure() { # label, command...
  local label=$1; shift
  /usr/bin/time -f "$label: %e s wall, %M KB peak RSS" "$@" > "$DIR/$label.log" 2> "$DIR/$label.err" \
    || { cat "$DIR/$label.err"; exit 1; }
  tail -1 "$DIR/$label.err"
}
measure leaderboard "$PB" leaderboard --results "$DIR/results" --out "$DIR/leaderboard"
measure site "$PB" site build --results "$DIR/results" --out "$DIR/site"
echo "rows ranked: $(grep -c 'external:submission' "$DIR/leaderboard/leaderboard.md")"
