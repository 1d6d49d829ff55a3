#!/usr/bin/env python3
"""How a counting embedder's reference-sequence 1-NN errors spread with the count (issue #21's
per-phase reading): for each offline report (offline*.json of `phasebench eval offline` on a
counting split), the signed mean and the standard deviation of (predicted - true) objects left
per true count, from the report's confusion matrix, and the variance per object, var / n averaged
over counts 2-12 (away from the ends, where the 0-15 range bounds the errors).

    python3 scripts/count_spread.py models/sup-counting-96-v3/offline-test.json runs/*/offline-test/offline.json
"""
import json
import sys


def spread(path):
    report = json.load(open(path))
    if report.get("task") != "counting":
        sys.exit(f"{path}: not a counting report (task {report.get('task')!r})")
    confusion = report["reference_sequence"]["confusion"]
    phases = len(confusion)
    rows = []
    for phase, row in enumerate(confusion):
        frames = sum(row)
        if frames == 0:
            continue
        # Phase p leaves (phases - 1 - p) objects: a predicted phase q is an error of p - q objects.
        errors = [(phase - q, c / frames) for q, c in enumerate(row)]
        mean = sum(e * w for e, w in errors)
        sd = sum((e - mean) ** 2 * w for e, w in errors) ** 0.5
        rows.append((phases - 1 - phase, mean, sd))
    rows.sort()
    middle = [sd * sd / n for n, _, sd in rows if 2 <= n <= 12]
    return report, rows, sum(middle) / len(middle) if middle else float("nan")


def main():
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    print("| report | embedder | split | sd of the count error at n = 0, 1, ..., 15 | mean signed error, n 2-12 | var / n, n 2-12 |")
    print("|---|---|---|---|---|---|")
    for path in sys.argv[1:]:
        report, rows, per_object = spread(path)
        sds = " ".join(f"{sd:.2f}" for _, _, sd in rows)
        signed = [m for n, m, _ in rows if 2 <= n <= 12]
        print(f"| {path} | {report['embedder']['name']} | {report['split']} | {sds} | "
              f"{sum(signed) / len(signed):+.2f} | {per_object:.2f} |")


if __name__ == "__main__":
    main()
