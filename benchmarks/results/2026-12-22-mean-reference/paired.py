#!/usr/bin/env python3
"""The paired table of README.md: each mean-reference row against the same embedder's
single-demonstration row on the same trials (the leaderboard pairs within one suite only).
Bootstrap: 2000 resamples of the trials within each goal, seed 0. Run from the repository root."""
import numpy as np
import pyarrow.parquet as pq

R = 'benchmarks/results/'
ROWS = [
    ('counting', 'supervised-10k', '2026-12-18-counting-96/suites/counting-96-v1-supervised-10k'),
    ('counting', 'tcn-96', '2026-12-18-counting-96/suites/counting-96-v1-tcn-96'),
    ('counting', 'tcn-gn-96-cycle2', '2026-12-18-counting-96/suites/counting-96-v1-tcn-gn-96-cycle2'),
    ('pouring', 'supervised-2k-2400', '2026-12-17-world-v4/suites/pouring-96-v1-supervised-2k-2400'),
    ('pouring', 'tcn-pouring-96-v4', '2026-12-17-world-v4/suites/pouring-96-v1-tcn-pouring-96-v4'),
    ('pouring', 'tcn-gn-pouring-96-v4', '2026-12-17-world-v4/suites/pouring-96-v1-tcn-gn-pouring-96-v4'),
]
print('| row | trials | success: one demonstration -> mean of ten | paired difference [95 %] '
      '| mean abs error | paired difference [95 %] | worst goal mean abs error |')
print('|---|---|---|---|---|---|---|')
for task, name, single in ROWS:
    mean = f'{R}2026-12-22-mean-reference/suites/{task}-96-mean-v1-{name}/results.parquet'
    a = pq.read_table(mean).to_pydict()
    b = pq.read_table(R + single + '/results.parquet').to_pydict()
    assert a['trial'] == b['trial'] and a['world_seed'] == b['world_seed'], name
    ea, eb = (np.abs(np.array(t['error'], float)) for t in (a, b))
    sa, sb = (np.array(t['success'], float) for t in (a, b))
    g = np.array(a['goal_phase'])
    groups = [np.where(g == x)[0] for x in np.unique(g)]
    rng = np.random.default_rng(0)
    ds, de = [], []
    for _ in range(2000):
        idx = np.concatenate([rng.choice(ix, len(ix)) for ix in groups])
        ds.append((sa - sb)[idx].mean())
        de.append((ea - eb)[idx].mean())
    worst = lambda e: max(e[ix].mean() for ix in groups)
    lo, hi = np.percentile(ds, [2.5, 97.5])
    elo, ehi = np.percentile(de, [2.5, 97.5])
    print(f'| {task} {name} | {len(sa)} | {sb.mean():.3f} -> {sa.mean():.3f} '
          f'| {sa.mean() - sb.mean():+.3f} [{lo:+.3f}, {hi:+.3f}] | {eb.mean():.2f} -> {ea.mean():.2f} '
          f'| {ea.mean() - eb.mean():+.2f} [{elo:+.2f}, {ehi:+.2f}] | {worst(eb):.2f} -> {worst(ea):.2f} |')
