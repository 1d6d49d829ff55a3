#!/usr/bin/env python3
"""How large the counting objects look to the robot (issue #21): for the objects in C at phase 0
of a dataset split's episodes, how many fall outside the robot view (their centres projected
outside the image) and their apparent diameter in pixels (twice a shape's largest radius or
half extent, 0.8 of a convex hull's farthest vertex, over its depth), read from the episode
logs' scene records and the frames' camera parameters.

    pip install mcap numpy pyarrow
    python3 lab/scripts/counting_object_pixels.py DATASET [SPLIT] [EPISODES]   # default: val 40
"""
import glob, json, sys

import numpy as np
import pyarrow.parquet as pq
from mcap.reader import make_reader


def radius(shape):
    if "half" in shape:
        return max(shape["half"])
    if "points" in shape:
        return 0.8 * max(sum(c * c for c in q) ** 0.5 for q in shape["points"])
    return shape["radius"]


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    root = sys.argv[1]
    split = sys.argv[2] if len(sys.argv) > 2 else "val"
    limit = int(sys.argv[3]) if len(sys.argv) > 3 else 40
    rows = pq.read_table(glob.glob(f"{root}/data/{split}/*.parquet"),
                         columns=["episode_id", "view", "phase", "is_robot_view", "extrinsics",
                                  "intrinsics", "width", "height"]).to_pylist()
    cameras = {r["episode_id"]: r for r in rows if r["is_robot_view"] and r["phase"] == 0}
    diameters, outside = [], 0
    for path in sorted(glob.glob(f"{root}/episodes/{split}/*.mcap"))[:limit]:
        episode = int(path.rsplit("-", 1)[1].split(".")[0])
        cam = cameras[episode]
        camera_from_world = np.linalg.inv(np.array(cam["extrinsics"]).reshape(4, 4))
        k = np.array(cam["intrinsics"]).reshape(3, 3)
        with open(path, "rb") as f:
            for _, _, message in make_reader(f).iter_messages(topics=["/scene"]):
                scene = json.loads(message.data)
                if scene["phase"] != 0:
                    continue
                for o in (o for o in scene["objects"] if o["in_area"]):
                    x, y, z, _ = camera_from_world @ np.array(o["position"] + [1.0])
                    u, v = k[0, 0] * x / z + k[0, 2], k[1, 1] * y / z + k[1, 2]
                    outside += not (z > 0 and 0 <= u < cam["width"] and 0 <= v < cam["height"])
                    diameters.append(2 * radius(o["shape"]) * k[0, 0] / z)
    d = np.array(diameters)
    print(f"{root} {split}: {len(d)} objects in C at phase 0, {outside} outside the robot view; "
          f"apparent diameter median {np.median(d):.1f} px (10th percentile {np.percentile(d, 10):.1f}, "
          f"90th {np.percentile(d, 90):.1f})")


main()
