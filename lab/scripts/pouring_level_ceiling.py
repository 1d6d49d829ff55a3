#!/usr/bin/env python3
"""What the fill level alone says about a pouring phase (issue #21): the reference-sequence 1-NN
of the policy, with each frame described not by an image but by its cup's true fill level (the
height below which 95 % of the in-cup particles' tops lie, over the cup's height), read from the
scene records of the episode logs. Any embedder that reads the level, however well, is bounded
by it; only cues beyond the level (the pile's shape, the particles seen through the glass) could
do better. Prints the accuracy and mean |delta phase| over every ordered pair of episodes, and
the level per phase (mean / std over episodes).

    pip install mcap numpy
    python3 lab/scripts/pouring_level_ceiling.py DATASET [SPLIT ...]   # default: val test
"""
import glob, json, sys

import numpy as np
from mcap.reader import make_reader


def levels(path):
    out = {}
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/scene"]):
            s = json.loads(message.data)
            height, r = s["cup"]["height"], s["particle_radius"]
            # In the cup: within its footprint (rim semi-axes < 6 cm) and below its rim.
            tops = sorted(p[2] + r for p in s["particles"]
                          if abs(p[0]) < 0.1 and abs(p[1]) < 0.1 and p[2] < height + r)
            out[s["phase"]] = tops[len(tops) * 95 // 100] / height if tops else 0.0
    return [out[k] for k in sorted(out)]


def main():
    root, *splits = sys.argv[1:] or [None]
    if root is None:
        sys.exit(__doc__)
    files = sorted(f for split in (splits or ["val", "test"])
                   for f in glob.glob(f"{root}/episodes/{split}/*.mcap"))
    if not files:
        sys.exit(f"{root}: no episode logs for splits {splits or ['val', 'test']}")
    level = np.array([levels(f) for f in files])
    n, phases = level.shape
    hits, errors = [], []
    for q in range(n):
        for ref in range(n):
            if ref != q:
                nn = np.abs(level[ref][None, :] - level[q][:, None]).argmin(axis=1)
                hits.extend(nn == np.arange(phases))
                errors.extend(np.abs(nn - np.arange(phases)))
    print(f"{n} episodes: level 1-NN accuracy {np.mean(hits):.3f}, mean |delta phase| {np.mean(errors):.2f}")
    print("level per phase (mean/std):", " ".join(f"{m:.2f}/{s:.2f}" for m, s in zip(level.mean(0), level.std(0))))


main()
