"""Re-encodes a LeRobot dataset's image cameras as video with LeRobot's own writer
(`LeRobotDataset.create(..., use_videos=True)`, LeRobot's default codec), so that
`phasebench eval offline --data lerobot:DIR` can be checked on the video layout real LeRobot
datasets use.

Usage: python to_video.py SRC DST
"""
import sys

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

src_root, dst_root = sys.argv[1], sys.argv[2]
src = LeRobotDataset("phasebench/export", root=src_root)
skip = {"timestamp", "frame_index", "episode_index", "index", "task_index"}
features = {}
for k, f in src.meta.features.items():
    if k in skip:
        continue
    f = dict(f)
    if f["dtype"] == "image":
        f["dtype"] = "video"
    f["shape"] = tuple(f["shape"])
    features[k] = f
dst = LeRobotDataset.create("phasebench/video", fps=src.fps, features=features, root=dst_root,
                            use_videos=True)
cameras = src.meta.camera_keys
starts = src.meta.episodes["dataset_from_index"]
ends = src.meta.episodes["dataset_to_index"]
for e in range(src.num_episodes):
    for i in range(starts[e], ends[e]):
        item = src[i]
        frame = {"task": item["task"]}
        for k in features:
            if k in cameras:
                frame[k] = (item[k].permute(1, 2, 0).numpy() * 255.0).round().astype(np.uint8)
            else:
                frame[k] = item[k].numpy().reshape(1)
        dst.add_frame(frame)
    dst.save_episode()
dst.finalize()
print(f"wrote {dst_root}: {dst.num_episodes} episodes, {dst.num_frames} frames, video cameras "
      f"{dst.meta.video_keys}: {[dst.meta.features[k].get('info', {}).get('video.codec') for k in dst.meta.video_keys]}")
