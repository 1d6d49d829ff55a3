#!/usr/bin/env bash
# Issue #21's world-version-3 experiments, in the order they ran (one at a time; each
# `phasebench train` is deterministic, so only its wall-clock depends on what else runs):
# the same dataset seeds as the world-version-2 datasets of lab/experiments (the same worlds
# seen through version 3's cameras), then the supervised ceiling and the TCN on each task.
# Usage: lab/scripts/experiments_v3.sh [PHASEBENCH]   (default target/debug/phasebench)
#        ONLY="data/pouring-64-v3 pour-v3-tcc-warm-t005" lab/scripts/experiments_v3.sh   (only those)
# (the name says version 3: it began there; the 2026-12-17 runs at its end are on version 4)
set -euo pipefail
pb="${1:-${CARGO_TARGET_DIR:-target}/debug/phasebench}"
log() { echo "== $(date -u +%H:%M:%S) $*"; }
wanted() { [ -z "${ONLY:-}" ] || [[ " $ONLY " == *" $1 "* ]]; }
data() { # task episodes ood seed out [resolution [datagen options...]]
  local task="$1" episodes="$2" ood="$3" seed="$4" out="$5" resolution="${6:-64}"
  shift $(($# < 6 ? $# : 6))
  wanted "$out" || return 0
  [ -f "$out/manifest.json" ] || { log "datagen $out"; "$pb" datagen --task "$task" --episodes "$episodes" --ood-episodes "$ood" --resolution "$resolution" --seed "$seed" --world-version "${WORLD:-3}" --out "$out" "$@"; }
}
train() { # name
  wanted "$1" || return 0
  if [ -f "runs/$1/metrics.csv" ] && [ -f "runs/$1/done" ]; then return; fi
  log "train $1"
  if [ -d "runs/$1" ]; then "$pb" train --config "lab/configs/$1.toml" --out "runs/$1" --resume
  else "$pb" train --config "lab/configs/$1.toml" --out "runs/$1"; fi
  touch "runs/$1/done"
}
data pouring 400 40 1202 data/pouring-64-v3
train pour-v3-sup
train pour-v3-random
data counting 800 80 1201 data/counting-64-v3
train count-v3-sup
train count-v3-random
data counting 800 80 1201 data/counting-96-v3 96
train count-v3-96-sup
data pouring 400 40 1202 data/pouring-96-v3 96
train pour-v3-96-sup
# 2026-12-16: the counting runs for an hour and more (6000 steps, 288k images; the two ran side by
# side): the supervised ceiling with only its length changed, and the TCN with robot-view
# anchors (half the anchors from the robot's view).
train count-v3-sup-long
train count-v3-random-long
# 2026-12-16: the data lever. The same worlds' generator with 3200 in-distribution episodes: ids
# 0-639 are the 640 training episodes above (an episode's seed is derived from --seed and its
# id), 3040 training episodes in all (4.75x), 80 new val and 80 new test episodes, 80 test_ood.
# The supervised ceiling with only its data changed.
data counting 3200 80 1201 data/counting-64-v3-3k 64 --val-fraction 0.025 --test-fraction 0.025
train count-v3-3k-sup-long
# The TCN with the same data change (the two ran side by side).
train count-v3-3k-random-long
# 2026-12-16: the ceiling for 10000 steps (only the schedule's length changed), and temporal
# cycle consistency (TCC) as the TCN's objective: from the paper's initialization and from He
# initialization (temperatures 0.1 and 0.005), and warm-started from the shipped TCN
# (models/tcn-counting-64-v3, trained on the 640 episodes within these 3040) at 0.1 and 0.005;
# the control is the same warm start with the triplet loss. The four runs that did not learn
# (tcc, tcc-he, tcc-he-t005, tcc-warm) were stopped at step 300-400: their recorded curves
# in lab/experiments end there, and a rerun here trains them to the end of their schedule.
train count-v3-3k-sup-10k
train count-v3-3k-tcc
train count-v3-3k-tcc-he
train count-v3-3k-tcc-he-t005
train count-v3-3k-tcc-warm
train count-v3-3k-tcc-warm-t005   # = models/tcc-counting-64-v3
train count-v3-3k-random-warm
# 2026-12-16: the triplet loss and TCC in one step from scratch (the recipe of
# count-v3-3k-random-long, a 4000-step cosine schedule, plus the cycle term at temperature 0.005).
train count-v3-3k-tcn-tcc
# 2026-12-17: TCC warm-started on pouring (from models/tcn-pouring-64-v3, the recipe of
# count-v3-3k-tcc-warm-t005) with its control (the same warm start with the triplet loss), and
# the counting TCC warm start over a 6000-step schedule instead of 3000.
train pour-v3-tcc-warm-t005
train pour-v3-random-warm
train count-v3-3k-tcc-warm-long
# 2026-12-17: world version 4 (pouring physics whose pile does not compress; the same seeds, so
# the same cups, colours and cameras as data/pouring-64-v3), with the recipes of pour-v3-sup
# and pour-v3-random unchanged but for the data.
WGPU_BACKEND=vulkan WORLD=4 data pouring 400 40 1202 data/pouring-64-v4  # as 2026-12-17 drew it (lavapipe)
train pour-v4-sup
train pour-v4-random

# 2026-12-17: resolution on version 4 (96 px gave +0.05 on version 3), rendered through GL (the
# renderer's choice is pinned from 2026-12-17 on: datagen and the closed loop had switched to
# lavapipe (Vulkan) once ffmpeg's install pulled in mesa-vulkan-drivers; data/pouring-64-v4 of
# 2026-12-17 was drawn that way, reproduce it with WGPU_BACKEND=vulkan).
WORLD=4 data pouring 400 40 1202 data/pouring-96-v4 96
train pour-v4-96-sup
train pour-v4-96-random   # = models/tcn-pouring-96-v4 (2026-12-17)
# 2026-12-17: the 96 px ceiling over longer cosine schedules (1200 and 2400 steps).
train pour-v4-96-sup-long
train pour-v4-96-sup-2400
# 2026-12-17: training episodes 320 -> 1600 for the 96 px ceiling, nothing else changed (the same
# generator seed, so the 1600 include the 320; val and test are 40 other episodes each).
WORLD=4 data pouring 1680 40 1202 data/pouring-96-v4-2k 96 --val-fraction 0.0238 --test-fraction 0.0238
train pour-v4-96-2k-sup-2400
# The 320-episode ceiling's best checkpoint on the 1600-episode dataset's splits (its val and
# test are other episodes): the baseline the new run is read against, in lab/experiments/data-lever/.
if wanted data-lever-pouring; then
  for s in val test test_ood; do
    "$pb" eval offline --embedder tcn:runs/pour-v4-96-sup-2400 --data data/pouring-96-v4-2k --split "$s" \
      --out "runs/pour-v4-96-sup-2400-on-2k-$s"
  done
fi
# 2026-12-17: the paper's open question on a network that already orders a sequence: `random`
# (the control) and `adjacent` negatives, warm-started from the shipped version-4 pouring TCN
# (lr 1e-4 cosine over 1000 steps), and `adjacent` against count-v3-3k-random-warm on counting.
# These three ran on the AVX2 direct kernels (issue #23; the rows above on the GEMM).
train pour-v4-random-warm
train pour-v4-adjacent-warm
train count-v3-3k-adjacent-warm
# 2026-12-17: resolution on the counting ceiling with the data lever in place: the 3200 + 80
# episodes of data/counting-64-v3-3k (the same seed and fractions, so the same worlds and
# splits) drawn at 96 px, and count-v3-3k-sup-long's recipe on them over 5000 steps (50
# epochs; 6000 at 64 px). Trained on the weight gradient's panels (issue #23).
data counting 3200 80 1201 data/counting-96-v3-3k 96 --val-fraction 0.025 --test-fraction 0.025
train count-v3-96-3k-sup
# 2026-12-18: two levers on the 96 px ceiling, each count-v3-96-3k-sup's recipe with one change,
# read against its curve at equal steps (the same 5000-step cosine schedule, so the same
# learning rate at every step; its first 100 steps were re-run here and matched to the digit):
# global average pooling instead of the spatial softmax (with He initialization, without which
# it collapses: finding 3), and half the regression's images from the robot's view. Both were
# stopped early (the table says where). Then the fitting test: the same recipe on 112 of those
# training episodes (episodes 0-111, byte-identical) over 2000 steps, 13 passes over them.
train count-v3-96-3k-sup-average
train count-v3-96-3k-sup-robot
data counting 128 8 1201 data/counting-96-v3-small 96 --val-fraction 0.0625 --test-fraction 0.0625
train count-v3-96-small-sup
# The same fitting test at lr 3e-4 instead of 1e-3.
train count-v3-96-small-sup-lr3e-4
# 2026-12-19: the normalization lever on the fitting test: the paper's network with a group
# normalization (8 groups) between each convolution and its ReLU (the `paper-gn` variant),
# count-v3-96-small-sup's recipe otherwise.
train count-v3-96-small-sup-gn
# 2026-12-19: the same variant on count-v3-96-3k-sup's recipe (3040 episodes, 5000-step cosine),
# read against that run's curve at equal steps; then lr 3e-3 instead of 1e-3 with it and without
# it (the paper's network). All three were stopped early (the table says where).
train count-v3-96-3k-sup-gn
train count-v3-96-3k-sup-gn-lr3e-3
train count-v3-96-3k-sup-lr3e-3
# 2026-12-19: the capacity lever on the same recipe (the paper's layers, lr 1e-3, 5000-step
# cosine): every convolution twice as wide (64-64-128-128-256-256, ~3x the step time), and only
# the four layers after the first pool twice as wide (32-32-128-128-256-256, ~1.6x); the two ran
# side by side, one thread each. The wide one sat at the constant prediction (val loss 0.21,
# spread 0.009, chance 1-NN) to step 200, collapsed as the plain network at lr 3e-3 did, and was
# stopped there; the same widths with the group normalization (`paper-gn`'s 8 groups), which
# starts the network apart, replaced it, read against count-v3-96-3k-sup-gn at equal steps.
train count-v3-96-3k-sup-wide
train count-v3-96-3k-sup-deep-wide
train count-v3-96-3k-sup-gn-wide
# The deep-wide network fitted slower than the control at every step (stopped at 1300). With
# Adam every weight moves by about the learning rate whatever its layer's fan-in, so a layer
# twice as wide, initialized with weights 1/sqrt(2) as large, takes relatively larger steps
# (the argument of maximal-update parametrization): the same network at half the learning rate.
train count-v3-96-3k-sup-deep-wide-lr5e-4
# 2026-12-20: the read-out's resolution on the same recipe, read against count-v3-96-3k-sup and
# count-v3-96-3k-sup-average (global average pooling, He initialization) at equal steps: the
# last max-pool dropped (the final map 12x12 instead of 6x6) with average pooling and with the
# paper's spatial softmax, and the last two dropped (24x24) with average pooling; ran two at a
# time, one thread each. A count is how much of a feature there is, and four max-pools merge a
# pile's neighbouring objects into one maximum before the read-out sees them.
train count-v3-96-3k-sup-avg-pool234
train count-v3-96-3k-sup-avg-pool23
train count-v3-96-3k-sup-pool234
# 2026-12-20: images seen at 96 px: the best recipe so far (count-v3-96-3k-sup-gn-lr3e-3: the
# group normalization, lr 3e-3) with the cosine schedule over 10000 steps (480 k images) instead
# of 5000. Then the objective: the nearest-prototype classification ceiling
# (`phase-classification`, temperature 0.01) from scratch on the same recipe (stopped at 400),
# and warm-started from count-v3-96-3k-sup-gn-lr3e-3's best checkpoint at lr 3e-4 over 500
# steps beside the same warm start continuing the regression (the two ran side by side, one
# thread each). Never three 96 px trainings on these 3040 episodes at once on a 24 GB machine:
# each holds ~8 GB (the third was killed for memory and resumed with --resume).
train count-v3-96-3k-sup-gn-lr3e-3-10k
train count-v3-96-3k-sup-gn-lr3e-3-ce
train count-v3-96-3k-sup-gn-warm-reg
train count-v3-96-3k-sup-gn-warm-ce
# 2026-12-20: the first counting TCNs at 96 px (no labels): random negatives with robot-view
# anchors on the 3040 episodes over 8000 steps, the paper's network with the 64 px TCN's recipe
# (lr 3e-4, cosine) and the paper-gn variant at the same learning rate (at lr 1e-3 it sat
# collapsed, loss = margin and spread 0, through its first two epochs and was replaced). Side by
# side, one thread each (RAYON_NUM_THREADS=1): two 96 px runs fit the 24 GB, a third does not.
train count-v3-96-3k-random
train count-v3-96-3k-random-gn
# ... then the paper's open question on the variant: warm-started from models/tcn-gn-counting-96-v3
# (count-v3-96-3k-random-gn's best checkpoint) at lr 1e-4 over 500 steps, adjacent against
# random negatives, side by side on one thread each.
train count-v3-96-3k-gn-adjacent-warm
train count-v3-96-3k-gn-random-warm
# 2026-12-20: a second cosine cycle for the counting variant (the curve rose to the end of its
# 8000 steps): warm-started from models/tcn-gn-counting-96-v3 at the same lr 3e-4 over 6000
# more steps, sampler seed 2 (fresh triplets); beside it the first pouring TCN on the 1600
# training episodes of data/pouring-96-v4-2k (paper-gn, random negatives, robot-view anchors
# 0.5, 6000 steps). Side by side, one thread each.
train count-v3-96-3k-random-gn-cycle2
train pour-v4-96-2k-random-gn
# ... then, alone on two threads, the pouring ceiling with the counting ceiling's best recipe
# (paper-gn, lr 3e-3; count-v3-96-3k-sup-gn-lr3e-3) on the same 1600 episodes, 3000 steps,
# against pour-v4-96-2k-sup-2400 (the paper network at lr 1e-3).
train pour-v4-96-2k-sup-gn-lr3e-3
# 2026-12-22: a second cosine cycle for the pouring variant (its curve rose to the end of its
# 6000 steps): warm-started from models/tcn-gn-pouring-96-v4 at the same lr 3e-4 over 4000 more
# steps, sampler seed 2 (fresh triplets); one thread (RAYON_NUM_THREADS=1).
train pour-v4-96-2k-random-gn-cycle2
log "all done"
