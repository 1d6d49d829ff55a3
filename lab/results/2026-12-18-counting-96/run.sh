#!/usr/bin/env bash
# The closed-loop results of issue #21 at 96 px on counting: the full counting-96-v1 suite
# (counting-v3's trials rendered at 96 px) for the oracle, the baselines and the supervised
# ceiling trained on the 3040 training episodes of data/counting-96-v3-3k
# (count-v3-96-3k-sup of lab/scripts/experiments_v3.sh, copied to runs/ here so that its row can be
# re-run from a clean checkout), into suites/<suite>-<name>/ here. Run from the repository root.
# The 64 px comparator (the same recipe on the same episodes at 64 px) is the `supervised-3k`
# row of ../2026-12-16-world-v3.
# Usage: lab/results/2026-12-18-counting-96/run.sh [PHASEBENCH]
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
here=lab/results/2026-12-18-counting-96
source lab/scripts/result_rows.sh
run counting-96-v1 supervised-3k "tcn:$here/runs/count-v3-96-3k-sup"
# 2026-12-20: the shipped ceiling, the best recipe over 10000 steps (models/sup-counting-96-v3).
run counting-96-v1 supervised-10k "tcn:models/sup-counting-96-v3"
# 2026-12-20: the first 96 px counting TCN (no labels; count-v3-96-3k-random).
run counting-96-v1 tcn-96 "tcn:models/tcn-counting-96-v3"
# ... and its paper-gn variant (count-v3-96-3k-random-gn), chosen on validation.
run counting-96-v1 tcn-gn-96 "tcn:models/tcn-gn-counting-96-v3"
for e in oracle pixels random-init; do run counting-96-v1 "$e" "$e"; done
# 2026-12-20: the variant after a second cosine cycle (count-v3-96-3k-random-gn-cycle2: 6000 more
# steps from models/tcn-gn-counting-96-v3 at lr 3e-4), models/tcn-gn-counting-96-v3-cycle2.
run counting-96-v1 tcn-gn-96-cycle2 "tcn:models/tcn-gn-counting-96-v3-cycle2"
