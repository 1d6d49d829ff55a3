"""The Meta-World benchmark's table from the files run.sh leaves in OUT.

Usage: python summary.py OUT
"""
import csv
import json
import re
import sys
from pathlib import Path

out = Path(sys.argv[1])
log = (out / "run.log").read_text()
train_s = {m[0]: float(m[1]) for m in re.findall(r"^train (\S+): ([\d.]+) s$", log, re.M)}
progress_s = {m[0]: float(m[1]) for m in re.findall(r"^progress (\S+): ([\d.]+) s$", log, re.M)}
frames = dict(re.findall(r"^wrote \S+/(\S+)\.parquet: (\d+) frames", log, re.M))
print(log.splitlines()[0])
print()
print("| data | train episodes | held-out test episodes | VOC tcn | VOC pixels | VOC random-init "
      "| alignment tau tcn / pixels / random-init | best epoch (val VOC) | training s | "
      "progress frames/s | RABCWeights |")
print("|---|---|---|---|---|---|---|---|---|---|---|")
for cfg in sorted(out.glob("*.config.json")):
    d = cfg.name.removesuffix(".config.json")
    rec = json.loads(cfg.read_text())["lerobot"]["recorded"]
    rep = {n: json.loads((out / f"{d}.{n}.offline.json").read_text())
           for n in ["tcn", "pixels", "random-init"]}
    rows = list(csv.DictReader(open(out / f"{d}.metrics.csv")))
    best = max(rows[1:], key=lambda r: float(r["val_voc"]))
    rabc = json.loads((out / f"{d}.rabc.json").read_text())
    fps = int(frames[d]) / progress_s[d] if d in frames and d in progress_s else float("nan")
    voc = lambda n: rep[n]["value_order"]["voc"]
    tau = " / ".join(f"{rep[n]['alignment']['kendall_tau']:.3f}" for n in rep)
    print(f"| {d} | {len(rec['train'])} | {rep['tcn']['episodes']} | **{voc('tcn'):.3f}** | "
          f"{voc('pixels'):.3f} | {voc('random-init'):.3f} | {tau} | {best['epoch']} "
          f"({float(best['val_voc']):.3f}) | {train_s.get(d, float('nan')):.0f} | {fps:.0f} | "
          f"{rabc['frames_loaded']} frames, mean weight {rabc['raw_mean_weight']:.3f} |")
