"""Loads a phasebench progress file as `lerobot-train --use_rabc --rabc_progress_path FILE`
does (lerobot 0.4.4, `scripts/lerobot_train.py`: `RABCWeights(progress_path, chunk_size=the
policy's, head_mode="sparse", kappa=0.01, epsilon=1e-6)`), then weights real training batches:
`LeRobotDataset` over the file's episodes, a shuffled `DataLoader`, and for each batch
`compute_batch_weights(batch)` on the batch's `index` and the RA-BC loss
`sum(w_i * l_i) / (sum(w_i) + 1e-6)` of a per-sample loss. In lerobot 0.4.4 only pi0 and pi05
take a per-sample loss (`forward(batch, reduction="none")`); their weights are gigabytes from
the Hugging Face Hub, out of reach here, so this runs every step of the RA-BC path but the
policy's forward pass (the per-sample loss here is the action's squared norm).

Usage: python rabc_check.py FILE DATASET_DIR [CHUNK_SIZE (default 50, pi0's)] [BATCHES]
"""
import json
import sys

import pyarrow.parquet as pq
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset
from lerobot.utils.rabc import RABCWeights

path, root = sys.argv[1], sys.argv[2]
chunk = int(sys.argv[3]) if len(sys.argv) > 3 else 50
batches = int(sys.argv[4]) if len(sys.argv) > 4 else 4
w = RABCWeights(progress_path=path, chunk_size=chunk, head_mode="sparse", kappa=0.01,
                epsilon=1e-6, device=torch.device("cpu"))
episodes = sorted(set(pq.read_table(path, columns=["episode_index"]).column(0).to_pylist()))
ds = LeRobotDataset("phasebench/metaworld", root=root, episodes=episodes)
loader = torch.utils.data.DataLoader(ds, batch_size=16, shuffle=True,
                                     generator=torch.Generator().manual_seed(0))
seen, means, losses = 0, [], []
for k, batch in enumerate(loader):
    if k == batches:
        break
    weights, stats = w.compute_batch_weights(batch)
    assert weights.shape == batch["index"].shape and torch.isfinite(weights).all(), weights
    per_sample = batch["action"].pow(2).sum(dim=-1)
    loss = (per_sample * weights).sum() / (weights.sum() + 1e-6)
    assert torch.isfinite(loss)
    seen += len(weights)
    means.append(stats["raw_mean_weight"])
    losses.append(float(loss))
print(json.dumps({
    "file": path,
    "frames_loaded": len(w.progress_lookup),
    "episodes": len(w.episode_boundaries),
    "chunk_size": chunk,
    "delta_mean": float(w.delta_mean),
    "delta_std": float(w.delta_std),
    "batches": len(means),
    "frames_weighted": seen,
    "raw_mean_weight": sum(means) / max(len(means), 1),
    "weighted_loss_first_batch": losses[0] if losses else None,
}))
