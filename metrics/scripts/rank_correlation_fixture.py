#!/usr/bin/env python3
"""Writes metrics/tests/fixtures/rank_correlations.json: random inputs (many with ties) and
SciPy's Kendall tau-b and Spearman rho of each, the independent reference that
`phasebench_metrics::rank` is tested against (to 1e-9).

    pip install scipy numpy
    python3 metrics/scripts/rank_correlation_fixture.py > metrics/tests/fixtures/rank_correlations.json
"""
import json
import sys

import numpy as np
from scipy import stats

rng = np.random.default_rng(20261213)
cases = []
for i in range(60):
    n = int(rng.integers(2, 40))
    if i % 3 == 0:  # continuous values: no ties
        x, y = rng.normal(size=n), rng.normal(size=n)
    else:  # few distinct values: many ties
        k = int(rng.integers(2, 6))
        x = rng.integers(0, k, size=n).astype(float)
        y = (x + rng.integers(0, k, size=n)).astype(float) if i % 2 else rng.integers(0, k, size=n).astype(float)
    tau = stats.kendalltau(x, y, variant="b").statistic
    rho = stats.spearmanr(x, y).statistic
    cases.append({
        "x": x.tolist(),
        "y": y.tolist(),
        "kendall_tau_b": None if np.isnan(tau) else float(tau),
        "spearman_rho": None if np.isnan(rho) else float(rho),
    })
json.dump({"generator": "scipy " + __import__("scipy").__version__, "cases": cases}, sys.stdout, indent=1)
print()
