#!/usr/bin/env python3
"""One JSON list of `eval offline` reports' reference-sequence scores, with the embedder's and the
dataset's digests, for docs/experiments (the runs themselves are not committed):

    python3 scripts/offline_summary.py [--merge docs/experiments/fitting-test.json] \
        runs/NAME/offline-small-train/offline.json ... > docs/experiments/fitting-test.json

With --merge, the entries already in that file are kept unless a report of the same path is given
(a report given again replaces its entry); the list is sorted by report path. A report that is
missing, truncated or not an offline report is refused by name.
"""
import json, pathlib, sys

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

main()
