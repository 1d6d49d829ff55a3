#!/usr/bin/env python3
"""PyTorch reference *training* on a phasebench dataset: the same network as
`tcn_train_bench.py` (PyTorch's default initialization), the paper's random sampler (anchor and
positive: the same phase in two views of one episode; negative: another phase of the anchor's
sequence), triplet loss on squared L2 with margin 0.2, Adam, 100 steps of 16 triplets per epoch,
and per epoch the validation violation rate, cross-episode 1-NN phase accuracy and embedding
spread, as `phasebench train` reports them. It reads the Parquet shards with pyarrow.

    python3 lab/pytorch/tcn_train_reference.py DATASET_DIR LR EPOCHS [random|adjacent]

Used in issue #4 to tell a learning problem from a bug: on a 120-episode 64x64 counting set
with lr 1e-4 it learns (epoch 1: violation 0.887) like `phasebench train` does (0.932).
Not part of the test suite.
"""
import sys, io, glob, time, numpy as np, torch, torch.nn as nn, torch.nn.functional as F
import pyarrow.parquet as pq
from PIL import Image
sys.path.insert(0, __import__('os').path.dirname(__import__('os').path.abspath(__file__)))
from tcn_train_bench import Tcn
torch.set_num_threads(2); torch.manual_seed(0); rng = np.random.default_rng(0)
root = sys.argv[1]; lr = float(sys.argv[2]); epochs = int(sys.argv[3]); mode = sys.argv[4] if len(sys.argv) > 4 else 'random'
def load(split):
    rows = []
    for f in sorted(glob.glob(f'{root}/data/{split}/*.parquet')):
        t = pq.read_table(f, columns=['episode_id', 'view', 'phase', 'image']).to_pylist()
        rows += t
    rows.sort(key=lambda r: (r['episode_id'], r['view'], r['phase']))
    X = np.stack([np.asarray(Image.open(io.BytesIO(r['image']['bytes'])).convert('RGB')) for r in rows])
    keys = np.array([(r['episode_id'], r['view'], r['phase']) for r in rows])
    return torch.tensor(X).permute(0, 3, 1, 2).float() / 255.0, keys
Xtr, ktr = load('train'); Xva, kva = load('val')
mean = Xtr.mean((0, 2, 3), keepdim=True); std = Xtr.std((0, 2, 3), keepdim=True)
Xtr = (Xtr - mean) / std; Xva = (Xva - mean) / std
P = 16
def index(keys):
    seqs = {}
    for i, (e, v, p) in enumerate(keys): seqs.setdefault((e, v), [None] * P)[p] = i
    return seqs
def triplets(keys, n, rng):
    seqs = index(keys); names = list(seqs); out = []
    for _ in range(n):
        e, v = names[rng.integers(len(names))]; p = rng.integers(P)
        others = [s for s in names if s[0] == e and s[1] != v]
        o = others[rng.integers(len(others))]
        if mode == 'adjacent':
            q = p + rng.choice([-1, 1]) if 0 < p < P - 1 else (1 if p == 0 else P - 2)
        else:
            q = rng.integers(P - 1); q = q + 1 if q >= p else q
        out.append((seqs[(e, v)][p], seqs[o][p], seqs[(e, v)][q]))
    return np.array(out)
vt = triplets(kva, 512, np.random.default_rng(1))
model = Tcn(); opt = torch.optim.Adam(model.parameters(), lr=lr)
def evaluate():
    model.eval()
    with torch.no_grad():
        E = torch.cat([model(Xva[i:i + 64]) for i in range(0, len(Xva), 64)])
    d = lambda a, b: ((E[a] - E[b]) ** 2).sum(1)
    viol = ((d(vt[:, 0], vt[:, 1]) - d(vt[:, 0], vt[:, 2]) + 0.2) > 0).float().mean().item()
    D = torch.cdist(E, E); ep = torch.tensor(kva[:, 0]); D[ep[:, None] == ep[None, :]] = 1e9
    nn_ = D.argmin(1); acc = (torch.tensor(kva[:, 2])[nn_] == torch.tensor(kva[:, 2])).float().mean().item()
    spread = ((E - E.mean(0)) ** 2).sum(1).mean().item()
    model.train(); return viol, acc, spread
print('epoch 0', evaluate(), flush=True)
for ep in range(1, epochs + 1):
    t0 = time.time(); L = 0
    for step in range(100):
        t = triplets(ktr, 16, rng)
        e = model(torch.cat([Xtr[t[:, 0]], Xtr[t[:, 1]], Xtr[t[:, 2]]]))
        a, p, n = e[:16], e[16:32], e[32:]
        loss = F.relu(((a - p) ** 2).sum(1) - ((a - n) ** 2).sum(1) + 0.2).mean()
        opt.zero_grad(); loss.backward(); opt.step(); L += loss.item()
    print('epoch', ep, 'train', round(L / 100, 4), evaluate(), round(time.time() - t0, 1), 's', flush=True)
