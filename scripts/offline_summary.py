#!/usr/bin/env python3
"""One JSON list of `eval offline` reports' reference-sequence scores, with the embedder's and the
dataset's digests, for lab/experiments (the runs themselves are not committed):

    python3 scripts/offline_summary.py [--merge lab/experiments/fitting-test.json] \
        runs/NAME/offline-small-train/offline.json ... > lab/experiments/fitting-test.json

With --merge, the entries already in that file are kept unless a report of the same path is given
(a report given again replaces its entry); the list is sorted by report path. A report that is
missing, truncated or not an offline report is refused by name.
"""
import json, pathlib, sys


def within_one(confusion):
    """The share of lookups within one phase of the truth (rows: true phase)."""
    total = sum(map(sum, confusion))
    near = sum(c for t, row in enumerate(confusion) for p, c in enumerate(row) if abs(t - p) <= 1)
    return near / total if total else float("nan")


def kendall_tau_b(x, y):
    """Kendall's tau-b (ties on either side), as phasebench computes it
    (phasebench_metrics::kendall_tau_b); NaN when a side is constant."""
    c = d = tx = ty = 0
    for i in range(len(x)):
        for j in range(i + 1, len(x)):
            dx, dy = x[i] - x[j], y[i] - y[j]
            if dx == 0 and dy == 0:
                tx += 1; ty += 1
            elif dx == 0:
                tx += 1
            elif dy == 0:
                ty += 1
            elif (dx > 0) == (dy > 0):
                c += 1
            else:
                d += 1
    n0 = len(x) * (len(x) - 1) / 2
    den = ((n0 - tx) * (n0 - ty)) ** 0.5
    return (c - d) / den if den > 0 else float("nan")


def distance_tau(value_order):
    """Kendall's tau of a report's mean distance to the goal against the phase
    (ValueOrder::distance_tau): -1 when it falls at every phase."""
    dist = value_order["distance_mean"]
    return kendall_tau_b(list(range(len(dist))), dist)


def entry(path):
    p = pathlib.Path(path)
    try:
        r = json.loads(p.read_text())
        rs = r["reference_sequence"]
        return {
            "report": str(p),
            "embedder": r["embedder"],
            "dataset": r["dataset"],
            "dataset_sha256": r.get("dataset_sha256"),
            "split": r["split"],
            "episodes": r["episodes"],
            "ref_accuracy": round(rs["accuracy"], 4),
            "ref_mean_abs_error": round(rs["mean_abs_error"], 4),
            "ref_within_one": round(within_one(rs["confusion"]), 4),
            "voc": round(r["value_order"]["voc"], 4),
            "distance_tau": round(distance_tau(r["value_order"]), 4),
        }
    except (OSError, ValueError, KeyError, TypeError) as e:
        sys.exit(f"{p}: not a readable offline report ({type(e).__name__}: {e})")

def main():
    args = sys.argv[1:]
    entries = {}
    if args[:1] == ["--merge"]:
        if len(args) < 2:
            sys.exit("--merge FILE")
        merged = pathlib.Path(args[1])
        try:
            entries = {e["report"]: e for e in json.loads(merged.read_text())}
        except (OSError, ValueError, KeyError, TypeError) as e:
            sys.exit(f"{merged}: not a summary written by this script ({type(e).__name__}: {e})")
        args = args[2:]
    if not args and not entries:
        sys.exit(__doc__)
    for a in args:
        e = entry(a)
        entries[e["report"]] = e
    print(json.dumps([entries[k] for k in sorted(entries)], indent=1))

if __name__ == "__main__":
    main()
