#!/usr/bin/env python3
"""What a perfect counter of the robot view's pixels could say about a counting phase (issue #21),
the counting analogue of lab/scripts/pouring_level_ceiling.py.

Each robot-view frame is described not by its image but by what the image can show of the
objects: every object of the scene records (the episode logs) is projected through the frame's
own camera (the shard's extrinsics and intrinsics) as a disc of its volume-equivalent radius;
discs that overlap merge into one blob (an occlusion or a touching pair reads as one object), a
disc under `--min-px` pixels across is unresolved, and objects outside the image are unseen. A
frame's description is (blobs in area C, blobs in the storage tray); the reference-sequence 1-NN
of the policy is then taken over every ordered pair of episodes, ties split evenly (a query whose
description several reference phases share scores 1/k when its own phase is among the k).

Any embedder that reads the image, however well, is bounded by what the image shows; this
bound is generous (it ignores colour, lighting and the pattern the objects sit on, and treats a
merged pair as undecidable even when its shape would tell), so a low value says the world, not
the network, rules the task out, and a high one says the network is the lever.

    pip install mcap numpy pyarrow
    python3 lab/scripts/counting_visibility_ceiling.py DATASET [SPLIT ...] [--min-px 1.0] [--scale S]

`--scale S` multiplies every apparent radius (S = 1.5 previews a 96 px render of the same
worlds, 2 a 128 px one: the image grows, the objects with it).
"""
import argparse, glob, json, math

import numpy as np
import pyarrow.parquet as pq
from mcap.reader import make_reader


def radius(shape):
    """Volume-equivalent sphere radius of a scene-record shape (metres)."""
    k = shape["kind"]
    if k == "box":
        hx, hy, hz = shape["half"]
        v = 8 * hx * hy * hz
    elif k == "cylinder":
        v = math.pi * shape["radius"] ** 2 * 2 * shape["half_height"]
    elif k == "sphere":
        v = 4 / 3 * math.pi * shape["radius"] ** 3
    elif k == "capsule":
        r, h = shape["radius"], shape["half_height"]
        v = math.pi * r * r * 2 * h + 4 / 3 * math.pi * r ** 3
    else:  # convex hull: its bounding box's volume, halved (a hull fills about half of it)
        p = np.array(shape["points"])
        v = float(np.prod(p.max(0) - p.min(0))) / 2
    return (3 * v / (4 * math.pi)) ** (1 / 3)


def blobs(discs, merge):
    """Connected components of discs [(u, v, r_px)] that overlap (`touch`: any overlap) or of
    which one hides the other's centre (`occlude`)."""
    n = len(discs)
    parent = list(range(n))

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in range(n):
        for j in range(i + 1, n):
            (ui, vi, ri), (uj, vj, rj) = discs[i], discs[j]
            reach = ri + rj if merge == "touch" else max(ri, rj)
            if math.hypot(ui - uj, vi - vj) < reach:
                parent[find(i)] = find(j)
    return len({find(i) for i in range(n)})


def cameras(root, split, view):
    """{(episode, phase): (camera_from_world 4x4, K 3x3, width, height)} of `view`."""
    out = {}
    for f in glob.glob(f"{root}/data/{split}/*.parquet"):
        t = pq.read_table(f, columns=["episode_id", "view", "phase", "extrinsics", "intrinsics", "width", "height"],
                          filters=[("view", "=", view)]).to_pydict()
        for s, p, e, k, w, h in zip(t["episode_id"], t["phase"], t["extrinsics"], t["intrinsics"], t["width"], t["height"]):
            out[(s, p)] = (np.linalg.inv(np.array(e, dtype=np.float64).reshape(4, 4)),
                           np.array(k, dtype=np.float64).reshape(3, 3), w, h)
    return out


def describe(scene, cam, min_px, scale, merge):
    """(blobs in C, blobs in storage), per-object apparent diameters in C (px), and how many of
    the objects in storage are in the image."""
    cfw, k, w, h = cam
    groups = {"area": [], "storage": []}
    diameters = []
    stored = [0, 0]
    for o in scene["objects"]:
        p = cfw @ np.array([*o["position"], 1.0])
        if p[2] <= 1e-6:
            continue
        u, v = k[0, 0] * p[0] / p[2] + k[0, 2], k[1, 1] * p[1] / p[2] + k[1, 2]
        r_px = scale * k[0, 0] * radius(o["shape"]) / p[2]
        if o["in_area"]:
            diameters.append(2 * r_px)
        if o["in_storage"]:
            stored[0] += 1
            stored[1] += int(0 <= u < w and 0 <= v < h)
        if not (0 <= u < w and 0 <= v < h) or 2 * r_px < min_px:
            continue
        g = "area" if o["in_area"] else "storage" if o["in_storage"] else None
        if g:
            groups[g].append((scale * u, scale * v, r_px))
    return (blobs(groups["area"], merge), blobs(groups["storage"], merge)), diameters, stored


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("root")
    ap.add_argument("splits", nargs="*", default=["val", "test"])
    ap.add_argument("--min-px", type=float, default=1.0)
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--view", type=int, default=3, help="the robot view")
    ap.add_argument("--merge", choices=["touch", "occlude"], default="touch",
                    help="when two discs read as one blob: any overlap, or one over the other's centre")
    ap.add_argument("--features", choices=["both", "area"], default="both",
                    help="describe a frame by the blobs in C and in storage, or in C alone")
    a = ap.parse_args()
    feats, truth_area, diam, stored = [], [], [], np.zeros(2)
    for split in a.splits:
        cams = cameras(a.root, split, a.view)
        for f in sorted(glob.glob(f"{a.root}/episodes/{split}/*.mcap")):
            rows = {}
            with open(f, "rb") as fh:
                for _, _, m in make_reader(fh).iter_messages(topics=["/scene"]):
                    s = json.loads(m.data)
                    rows[s["phase"]] = s
            episode = int(f.rsplit("-", 1)[1].split(".")[0])  # episodes/SPLIT/episode-NNNNNN.mcap
            ep = []
            for phase in sorted(rows):
                d, ds, st = describe(rows[phase], cams[(episode, phase)], a.min_px, a.scale, a.merge)
                ep.append(d)
                stored += st
                diam.extend(ds)
                truth_area.append((d[0], rows[phase]["objects_in_area"]))
            ep = np.array(ep, dtype=float)
            feats.append(ep if a.features == "both" else ep[:, :1])
    if not feats:
        raise SystemExit(f"{a.root}: no episode logs for splits {a.splits}")
    n, phases = len(feats), feats[0].shape[0]
    hits, errors = [], []
    for q in range(n):
        for ref in range(n):
            if ref == q:
                continue
            dist = np.abs(feats[ref][None, :, :] - feats[q][:, None, :]).sum(-1)  # [query, ref]
            for p in range(phases):
                tied = np.flatnonzero(dist[p] == dist[p].min())
                hits.append(float(p in tied) / len(tied))
                errors.append(np.abs(tied - p).mean())
    seen = np.array(truth_area)
    print(f"{n} episodes, robot view {a.view}, scale {a.scale}, min {a.min_px} px, merge {a.merge}, "
          f"features {a.features}: "
          f"visible-count 1-NN accuracy {np.mean(hits):.3f}, mean |delta phase| {np.mean(errors):.2f}")
    print(f"objects in C: apparent diameter median {np.median(diam):.1f} px (10-90 %: "
          f"{np.percentile(diam, 10):.1f}-{np.percentile(diam, 90):.1f}); frames whose blobs in C equal "
          f"the objects in C: {np.mean(seen[:, 0] == seen[:, 1]):.3f}, mean shortfall "
          f"{np.mean(seen[:, 1] - seen[:, 0]):.2f} objects; objects in storage in the image: "
          f"{stored[1] / max(stored[0], 1):.3f}")


main()
