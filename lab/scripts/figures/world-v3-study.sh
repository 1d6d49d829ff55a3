#!/usr/bin/env bash
# Issue #21's learnability study in one figure: validation reference-sequence 1-NN (robot view)
# per training step (48 images a step) for the same worlds seen through world version 2's and
# version 3's cameras, the supervised ceiling (phase-regression) and the TCN (random negatives),
# both tasks, the supervised ceilings at 96 px, the 6000-step counting runs (the ceiling, and
# the TCN with robot-view anchors), and the same two on 3040 training episodes instead of 640
# (`-3k-`; their val split is other episodes of the same worlds' generator). Drawn from the curves recorded in lab/experiments/ into
# lab/experiments/world-v3/{pouring,counting}/ (the experiments' configs: lab/configs/; rerun them with
# lab/scripts/experiments_v3.sh).
cd "$(dirname "$0")/../../.." && source lab/scripts/figures/common.sh
# One figure per task (one panel of ten colours would repeat them).
draw() { # out runs...
  local out=$1; shift
  local metrics=()
  for r in "$@"; do
    [ -f "lab/experiments/$r.csv" ] && metrics+=("lab/experiments/$r.csv")
  done
  figure learning-curves --metrics "${metrics[@]}" --out "$out"
}
draw lab/experiments/world-v3/pouring pour-sup-softmax pour-v3-sup pour-v3-96-sup pour-random-long pour-v3-random
draw lab/experiments/world-v3/counting count-v2-sup-softmax count-v3-sup count-v3-96-sup count-v3-sup-long \
  count-v3-3k-sup-long count-v2-random-s1 count-v3-random count-v3-random-long count-v3-3k-random-long
# 2026-12-16: the objectives on the 3040 episodes: the TCN from scratch, the ceiling at 6000 and
# 10000 steps, temporal cycle consistency from scratch (flat at chance), and the two runs
# warm-started from the shipped TCN (their step 0 is its checkpoint): TCC and the triplet control;
# 2026-12-16: the triplet loss plus TCC from scratch (flat at chance).
# 2026-12-17: TCC warm-started on pouring (from models/tcn-pouring-64-v3 = pour-v3-random's best
# checkpoint) against the same warm start with the triplet loss, and the counting TCC warm start
# over a 6000-step schedule.
draw lab/experiments/world-v3/pouring-objectives pour-v3-random pour-v3-sup pour-v3-tcc-warm-t005 pour-v3-random-warm
draw lab/experiments/world-v3/counting-objectives count-v3-3k-random-long count-v3-3k-sup-long \
  count-v3-3k-sup-10k count-v3-3k-tcc count-v3-3k-tcc-warm-t005 count-v3-3k-random-warm count-v3-3k-tcn-tcc \
  count-v3-3k-tcc-warm-long
# 2026-12-17: world version 4 (pouring physics whose level says the phase): the ceiling at 64
# and 96 px (600 steps, and 1200 at 96 px) and the TCN at 64 and 96 px, against the same
# recipes on version 3.
# 2026-12-17: the 96 px ceiling over 2400 steps, on 320 and on 1600 training episodes (`-2k-`;
# its val split is 40 other episodes of the same generator).
draw lab/experiments/world-v3/pouring-v4 pour-v3-sup pour-v3-random pour-v4-sup \
  pour-v4-96-sup pour-v4-96-sup-long pour-v4-96-sup-2400 pour-v4-96-2k-sup-2400 pour-v4-random pour-v4-96-random
# 2026-12-17: the paper's open question on networks that already order a sequence: `random`
# and `adjacent` negatives warm-started from the shipped version-4 pouring TCN (step 0
# is its checkpoint), and `adjacent` against the `random` control from the shipped counting TCN.
draw lab/experiments/world-v3/negatives-warm pour-v4-random-warm pour-v4-adjacent-warm \
  count-v3-3k-random-warm count-v3-3k-adjacent-warm
# 2026-12-17: resolution on the counting ceiling with the data lever in place: the 96 px ceiling
# on the 3040 training episodes (5000 steps) against the same recipe at 64 px (6000 and 10000
# steps) and the 96 px and 64 px ceilings on 640 episodes.
draw lab/experiments/world-v3/counting-96 count-v3-sup-long count-v3-96-sup count-v3-3k-sup-long \
  count-v3-3k-sup-10k count-v3-96-3k-sup
# 2026-12-18: two levers on the 96 px counting ceiling, each read against count-v3-96-3k-sup at
# equal steps of the same schedule: global average pooling (He initialization) and half the
# regression's images from the robot's view (both stopped early).
draw lab/experiments/world-v3/counting-96-readout count-v3-96-3k-sup count-v3-96-3k-sup-average \
  count-v3-96-3k-sup-robot
# 2026-12-19: the optimization levers on the 96 px counting ceiling, read against
# count-v3-96-3k-sup at equal steps of the same schedule: the paper-gn variant (a group
# normalization of 8 groups after each convolution) at lr 1e-3, and lr 3e-3 with and without
# it (all three stopped early).
draw lab/experiments/world-v3/counting-96-norm count-v3-96-3k-sup count-v3-96-3k-sup-gn \
  count-v3-96-3k-sup-gn-lr3e-3 count-v3-96-3k-sup-lr3e-3
# 2026-12-19: the capacity lever on the 96 px counting ceiling, read against count-v3-96-3k-sup
# (and count-v3-96-3k-sup-gn for the normalized one) at equal steps of the same schedule: every
# convolution twice as wide (collapsed), the four layers after the first pool twice as wide at
# lr 1e-3 and 5e-4, and every convolution twice as wide with the group normalization.
draw lab/experiments/world-v3/counting-96-width count-v3-96-3k-sup count-v3-96-3k-sup-gn \
  count-v3-96-3k-sup-wide count-v3-96-3k-sup-deep-wide count-v3-96-3k-sup-deep-wide-lr5e-4 \
  count-v3-96-3k-sup-gn-wide
# 2026-12-20: the read-out's resolution on the 96 px counting ceiling, read against
# count-v3-96-3k-sup and count-v3-96-3k-sup-average at equal steps of the same schedule: the
# last max-pool dropped (a 12x12 final map instead of 6x6) with the spatial softmax and with
# global average pooling, and the last two dropped (24x24) with average pooling.
draw lab/experiments/world-v3/counting-96-pools count-v3-96-3k-sup count-v3-96-3k-sup-average \
  count-v3-96-3k-sup-pool234 count-v3-96-3k-sup-avg-pool234 count-v3-96-3k-sup-avg-pool23
# 2026-12-20: images seen and the objective on the 96 px counting ceiling: the best recipe
# (count-v3-96-3k-sup-gn-lr3e-3) over a 10000-step schedule against its 5000-step one, the
# nearest-prototype classification from scratch (stopped at 400), and both objectives warm-started
# from the 5000-step run's best checkpoint (their steps count from the warm start).
draw lab/experiments/world-v3/counting-96-steps-objective count-v3-96-3k-sup-gn-lr3e-3 \
  count-v3-96-3k-sup-gn-lr3e-3-10k count-v3-96-3k-sup-gn-lr3e-3-ce count-v3-96-3k-sup-gn-warm-reg \
  count-v3-96-3k-sup-gn-warm-ce
# 2026-12-20: the first counting TCNs at 96 px (no labels: random negatives, robot-view anchors,
# the paper network and paper-gn at lr 3e-4 over 8000 steps), against the 64 px TCN on the same
# worlds (count-v3-3k-random-long), the 96 px supervised ceilings that bound them, and the
# variant's warm starts with adjacent and random negatives (their steps count from the warm start).
draw lab/experiments/world-v3/counting-96-tcn count-v3-3k-random-long count-v3-96-3k-random \
  count-v3-96-3k-random-gn count-v3-96-3k-sup count-v3-96-3k-sup-gn-lr3e-3-10k \
  count-v3-96-3k-gn-adjacent-warm count-v3-96-3k-gn-random-warm
# 2026-12-20: a second cosine cycle for the counting variant (count-v3-96-3k-random-gn-cycle2, its
# steps count from the warm start at the first cycle's best checkpoint) against the first cycle,
# and the first pouring TCN on 1600 training episodes (pour-v4-96-2k-random-gn: paper-gn, robot
# anchors) against the shipped 96 px pouring TCN on 320 (pour-v4-96-random; its own val split, 40
# other episodes) and the 1600-episode ceiling (pour-v4-96-2k-sup-2400, the same val).
draw lab/experiments/world-v3/tcn-96-2026-12-20 count-v3-96-3k-random-gn \
  count-v3-96-3k-random-gn-cycle2 pour-v4-96-random pour-v4-96-2k-random-gn pour-v4-96-2k-sup-2400
