"""Loads a `phasebench dataset export --format lerobot` export with LeRobot's own
`LeRobotDataset` and checks every frame against the phasebench dataset it came from: the
episode, the frame index, the phase and count features, and every camera's pixels.

Usage: python check_lerobot.py PHASEBENCH_DATASET LEROBOT_EXPORT
"""
import glob
import io
import json
import sys

import numpy as np
import pyarrow.parquet as pq
from PIL import Image

import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset

src, root = sys.argv[1], sys.argv[2]
ds = LeRobotDataset("phasebench/export", root=root)
print(f"lerobot {lerobot.__version__}: LeRobotDataset loaded {root}: {ds.num_episodes} episodes, "
      f"{ds.num_frames} frames, fps {ds.fps}, cameras {ds.meta.camera_keys}")
info = json.load(open(f"{src}/meta/info.json"))
views = {f"observation.images.{v['name']}": v["index"] for v in info["views"]}
assert sorted(views) == sorted(ds.meta.camera_keys), (views, ds.meta.camera_keys)

episodes = ds.meta.episodes
native = {}
for split in set(episodes["phasebench/split"]):
    for path in glob.glob(f"{src}/data/{split}/*.parquet"):
        t = pq.read_table(path, columns=["episode_id", "view", "phase", "count", "image"])
        for r in t.to_pylist():
            native[(r["episode_id"], r["view"], r["phase"])] = r

video = {k for k in views if ds.meta.features[k]["dtype"] == "video"}
checked = worst = 0
total = 0.0
pairs = closer = 0
for i in range(len(ds)):
    item = ds[i]
    e = int(item["episode_index"])
    pid = int(episodes["phasebench/episode_id"][e])
    f = int(item["frame_index"])
    assert int(item["phase"]) == f, (e, f, item["phase"])
    for key, view in views.items():
        r = native[(pid, view, f)]
        assert int(item["count"]) == r["count"], (e, f, item["count"], r["count"])
        want = np.asarray(Image.open(io.BytesIO(r["image"]["bytes"])).convert("RGB"))
        got = (item[key].permute(1, 2, 0).numpy() * 255.0).round().astype(np.int64)
        assert got.shape == want.shape, (key, got.shape, want.shape)
        err = np.abs(got - want.astype(np.int64))
        diff = int(err.max())
        worst = max(worst, diff)
        total += float(err.mean())
        checked += 1
        if key not in video:
            assert diff == 0, (e, f, key, diff)  # images come back exactly
            continue
        # Video is lossy: a decoded frame should be closer to its own phase's image than to the
        # neighbouring phases' (the right frame came back); counted, then judged below.
        for g in (f - 1, f + 1):
            other = native.get((pid, view, g))
            if other is None:
                continue
            near = np.asarray(Image.open(io.BytesIO(other["image"]["bytes"])).convert("RGB"))
            pairs += 1
            closer += int(err.mean() < np.abs(got - near.astype(np.int64)).mean())
if video:
    assert total / checked < 6.0, total / checked
    assert closer >= 0.95 * pairs, (closer, pairs)
how = "identical" if not video else (
    f"within {total / checked:.2f} grey levels on average (video; closer to their own phase's "
    f"image than to a neighbouring phase's in {closer} of {pairs} comparisons)")
print(f"checked {len(ds)} frames x {len(views)} cameras = {checked} images against {src}: "
      f"phase, count and pixels {how} (max |pixel difference| {worst})")
