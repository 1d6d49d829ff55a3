#!/usr/bin/env python3
"""Model cards from the scorecard: each models/NAME/CARD.md gets (or has replaced) its section
"## On the paper's claims (held out)" with the scorecard rows of the model, read from a
scorecard.json that `phasebench scorecard` wrote (lab/results/scorecard/, by its run.sh).
The cards' dated "## Where it stands (DATE ...)" sections move to the lab notes,
lab/experiments/model-history.md, once.

    python3 scripts/card_scorecard.py lab/results/scorecard/scorecard.json
"""
import json
import pathlib
import re
import sys

SECTION = "## On the paper's claims (held out)"
HISTORY = pathlib.Path("lab/experiments/model-history.md")


def digits(v):
    """The decimals the leaderboard shows a value with: 1 from 10 up, else 3."""
    return 1 if v is not None and abs(v) >= 10 else 3


def value(r):
    v = r["value"]
    if v is None:
        return "n/a"
    d = digits(v)
    s = f"{v:.{d}f}"
    if r.get("ci_low") is not None and r.get("ci_high") is not None:
        s += f" [{r['ci_low']:.{d}f}, {r['ci_high']:.{d}f}]"
    return s


def section(name, rows):
    mine = [r for r in rows if r["embedder"].split(" (")[0] == name]
    if not mine:
        return None
    out = [SECTION, "",
           "From `lab/results/scorecard/scorecard.md` (`phasebench scorecard`: measures and "
           "verdict rules in `docs/scorecard.md`; 95 % stratified bootstrap intervals; closed loop on "
           "the full suites, offline on the held-out splits).", "",
           "| claim | measure | suite | value [95 % CI] | at | verdict |",
           "|---|---|---|---|---|---|"]
    for r in mine:
        out.append(f"| {r['claim']} | `{r['measure']}` | {r['suite']} | {value(r)} | "
                   f"{r.get('at') or ''} | {r['verdict'] or '-'} |")
    return "\n".join(out) + "\n"


def main():
    rows = json.loads(pathlib.Path(sys.argv[1]).read_text())["rows"]
    history = HISTORY.read_text() if HISTORY.exists() else (
        "# Model history (lab notes)\n\nWhat each shipped model's card said about it on the dates it "
        "was measured, moved here from the cards (which now say what the model is, how good it is "
        "held out and how to use and reproduce it).\n")
    for card in sorted(pathlib.Path("models").glob("*/CARD.md")):
        name = card.parent.name
        text = card.read_text()
        # The dated history, out of the card.
        parts = re.split(r"(?m)^(?=## )", text)
        dated = [p for p in parts if p.startswith("## Where it stands")]
        kept = [p for p in parts if not p.startswith("## Where it stands") and not p.startswith(SECTION)]
        if dated and f"\n## {name}\n" not in history:
            history += f"\n## {name}\n\n" + "".join(p.replace("## Where it stands", "### Where it stood", 1) for p in dated)
        new = section(name, rows)
        body = "".join(kept).rstrip() + "\n"
        if new:
            body += "\n" + new
        if dated:
            body += f"\nIts dated history: [lab/experiments/model-history.md](../../lab/experiments/model-history.md#{name}).\n"
        card.write_text(body)
        print(f"{card}: {len([r for r in rows if r['embedder'].split(' (')[0] == name])} scorecard rows, {len(dated)} dated sections moved")
    HISTORY.write_text(history.rstrip() + "\n")


if __name__ == "__main__":
    main()
