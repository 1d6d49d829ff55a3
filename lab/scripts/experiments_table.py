#!/usr/bin/env python3
"""The experiment table of issues #12 and #21: one line per config in lab/configs/ that
has a run under runs/NAME (metrics.csv) or a recorded curve lab/experiments/NAME.csv. A run's
curve is copied to lab/experiments/NAME.csv and its held-out reference-sequence metrics (from
runs/NAME/offline-{test,test_ood}/offline.json, where `eval offline` wrote them) to
lab/experiments/NAME.held-out.json, so the table regenerates on a machine without the runs.

    python3 lab/scripts/experiments_table.py [--runs runs] > lab/experiments/table.md
"""
import csv, json, math, pathlib, shutil, sys, tomllib

root = pathlib.Path(__file__).resolve().parent.parent.parent
runs = pathlib.Path(sys.argv[sys.argv.index("--runs") + 1]) if "--runs" in sys.argv else root / "runs"
out = root / "lab" / "experiments"
out.mkdir(parents=True, exist_ok=True)

sys.path.insert(0, str(root / "scripts"))  # offline_summary, shared with ship_model.py
sys.path.insert(0, str(root / "lab" / "scripts"))
from experiment_config import PAPER_CONVS  # noqa: E402  (the one copy of the paper's layers here)

# A run whose convolution widths or pools are not the paper network's says so in its network
# column.
PAPER_WIDTHS = [c[0] for c in PAPER_CONVS]
PAPER_POOLS = [c[3] for c in PAPER_CONVS]

def f(v, d=3):
    return "-" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{d}f}"

print("| experiment | data | objective / sampler | network (pooling, norm, widths, max-pools) | lr | steps | wall min | best val ref-1NN (epoch) | val ref err | val cross-ep 1NN | test ref-1NN / err | test_ood ref-1NN / err |")
print("|---|---|---|---|---|---|---|---|---|---|---|---|")
for cfg in sorted((root / "lab" / "configs").glob("*.toml")):
    name = cfg.stem
    metrics = runs / name / "metrics.csv"
    if metrics.exists():
        shutil.copyfile(metrics, out / f"{name}.csv")
    elif (out / f"{name}.csv").exists():
        metrics = out / f"{name}.csv"
    else:
        continue
    c = tomllib.loads(cfg.read_text())
    rows = list(csv.DictReader(metrics.open()))
    recorded = out / f"{name}.held-out.json"
    held_out = json.loads(recorded.read_text()) if recorded.exists() else {}
    if isinstance(held_out, list):
        # A summary by scripts/offline_summary.py (best and latest checkpoints, more measures):
        # the table shows the best checkpoint's, and the file is kept as written.
        held_out = {
            e["split"]: {"accuracy": e["ref_accuracy"], "mean_abs_error": e["ref_mean_abs_error"]}
            for e in held_out
            if "offline-best-" in e["report"] or "offline-latest-" not in e["report"]
        }
        recorded = None
    for split in ("test", "test_ood"):
        p = runs / name / f"offline-{split}" / "offline.json"
        if p.exists():
            r = json.loads(p.read_text())["reference_sequence"]
            held_out[split] = {"accuracy": r["accuracy"], "mean_abs_error": r["mean_abs_error"]}
    if held_out and recorded is not None:
        recorded.write_text(json.dumps(held_out, indent=1, sort_keys=True) + "\n")
    trained = [r for r in rows if int(r["epoch"]) > 0]
    if not trained:
        continue
    key = lambda r: float(r.get("val_ref_accuracy") or "nan")
    best = max(trained, key=key) if trained else None
    wall = sum(float(r["epoch_s"]) for r in rows) / 60
    held = []
    for split in ("test", "test_ood"):
        r = held_out.get(split)
        held.append(f"{f(r['accuracy'])} / {f(r['mean_abs_error'], 2)}" if r else "-")
    planned = c["epochs"] * c["steps_per_epoch"]
    stopped = "" if int(rows[-1]["steps"]) >= planned else f" of {planned} (stopped)"
    if c.get("init_from"):
        stopped += f", from {pathlib.Path(c['init_from']).name}"
    what = c["objective"] if c["objective"] != "triplet" else c["sampler"]
    if c["model"]["conv_init"] != "torch":
        what += f", {c['model']['conv_init']} init"
    if c.get("robot_anchor_fraction", 0) > 0:
        what += f", robot anchors {c['robot_anchor_fraction']:g}"
    if c["objective"] == "triplet" and c["positive_other_episode"] > 0:
        what += f", other-episode positives {c['positive_other_episode']}"
    network = c["model"]["pooling"]
    if c["model"].get("group_norm"):
        network += f", group norm {c['model']['group_norm']}"
    widths = [l["channels"] for l in c["model"]["convs"]]
    if widths != PAPER_WIDTHS:
        network += ", channels " + "-".join(map(str, widths))
    strides = [l["stride"] for l in c["model"]["convs"]]
    if any(st != 1 for st in strides):
        network += ", stride " + "-".join(map(str, strides))
    pools = [l["pool"] for l in c["model"]["convs"]]
    if pools != PAPER_POOLS:
        network += ", max-pool after " + ",".join(str(i + 1) for i, p in enumerate(pools) if p)
    print(f"| {name} | {c['data']} | {what} | {network} | {c['lr']:g} {c['lr_schedule']} "
          f"| {rows[-1]['steps']}{stopped} | {wall:.1f} | {f(key(best))} ({best['epoch']}) | {f(float(best['val_ref_phase_error']), 2)} "
          f"| {f(float(best['val_nn_accuracy']))} | {held[0]} | {held[1]} |")
