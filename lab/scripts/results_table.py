#!/usr/bin/env python3
"""The tables of a results directory's README, from its result files (never typed in): one
line per DIR/suites/<suite>-<name>/ (summary.json and results.parquet as `phasebench eval run`
wrote them).

    python3 lab/scripts/results_table.py lab/results/2026-12-16-world-v3
"""
import json, pathlib, sys

import pyarrow.parquet as pq

if len(sys.argv) != 2:
    sys.exit(__doc__)
here = pathlib.Path(sys.argv[1])
FULL = 345  # particles of a full cup (datagen's sim::pouring::FULL)

rows, pouring = [], []
for d in sorted((here / "suites").iterdir()):
    if not (d / "summary.json").exists():
        print(f"{d}: no summary.json (a row still running or interrupted), left out", file=sys.stderr)
        continue
    s = json.loads((d / "summary.json").read_text())
    worst = max(g["mean_abs_error"] for g in s["per_goal"])
    wall = s["wall_s"]
    rows.append(
        f"| {s['suite']} | {s['embedder']} | {s['trials']} | {s['success_rate']:.3f} "
        f"| {s['mean_abs_error']:.2f} | {worst:.2f} | {' / '.join(map(str, s['stops']))} "
        f"| {int(wall // 60)}:{wall % 60:04.1f} |"
    )
    if s["suite"].startswith("pouring"):
        errors = [abs(e) for e in pq.read_table(d / "results.parquet", columns=["error"])["error"].to_pylist()]
        within = lambda t: sum(e <= t for e in errors) / len(errors)
        pouring.append(f"| {d.name} | {within(15):.3f} | {within(FULL / 10):.3f} |")

print("| suite | embedder | trials | success | mean abs error | worst goal's mean abs error | stops at goal / cap / planner failure | wall |")
print("|---|---|---|---|---|---|---|---|")
print("\n".join(rows))
print()
print('"Within 10 % of full" (34.5 particles, the issue\'s tilted-camera goal), from the same rows:')
print()
print("| row | within 15 (one pour) | within 34.5 (10 % of full) |")
print("|---|---|---|")
print("\n".join(pouring))
