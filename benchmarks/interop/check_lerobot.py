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

checked = worst = 0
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
        diff = int(np.abs(got - want.astype(np.int64)).max())
        worst = max(worst, diff)
        assert diff == 0, (e, f, key, diff)
        checked += 1
print(f"checked {len(ds)} frames x {len(views)} cameras = {checked} images against {src}: "
      f"phase, count and pixels identical (max |pixel difference| {worst})")
