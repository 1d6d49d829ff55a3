#!/usr/bin/env python3
"""Ships a training run as a reference model under models/NAME (issue #12): the run's
config.json (so `--embedder tcn:models/NAME` loads it like a run), metrics.csv, the best
checkpoint, the experiment config it was trained from, its held-out offline reports, and a
CARD.md saying how to regenerate the data, retrain and what it scored.

    python3 scripts/ship_model.py --run runs/X --config lab/configs/X.toml \
        --name tcn-pouring-64 --datagen "phasebench datagen --task pouring ..." [--force] \
        [--rescore DATA [--phasebench BIN]]

--rescore DATA scores the shipped copy again on DATA's held-out splits (the splits the run has
reports for), so that the reports, and every leaderboard, figure and site page drawn from them,
name `tcn:models/NAME` (something a user can load) instead of the run they were first scored as;
the card's numbers come from those reports, and a split whose headline numbers differ from the
run's report is named on stderr (another CPU's rounding can break a near tie). The card is
written last: a models/NAME without CARD.md is an interrupted shipping (rerun it with --force).
"""
import argparse, csv, hashlib, json, os, pathlib, shutil, subprocess, sys, tempfile

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from offline_summary import distance_tau, within_one  # noqa: E402

ap = argparse.ArgumentParser()
ap.add_argument("--run", required=True)
ap.add_argument("--config", required=True)
ap.add_argument("--name", required=True)
ap.add_argument("--datagen", required=True)
ap.add_argument("--force", action="store_true")
ap.add_argument("--rescore", metavar="DATA", help="re-score the shipped copy on this dataset")
ap.add_argument("--phasebench", metavar="BIN", help="the phasebench binary --rescore runs "
                "(default: $CARGO_TARGET_DIR/debug/phasebench)")
a = ap.parse_args()
root = pathlib.Path(__file__).resolve().parent.parent
run, out = pathlib.Path(a.run), root / "models" / a.name
if out.exists() and not a.force:
    sys.exit(f"{out}: exists; pass --force to replace it")
tmp = out.with_name(out.name + ".partial")
shutil.rmtree(tmp, ignore_errors=True)
(tmp / "checkpoints" / "best").mkdir(parents=True)
for f in ("config.json", "metrics.csv"):
    shutil.copyfile(run / f, tmp / f)
for f in ("model.bpk", "state.json"):
    shutil.copyfile(run / "checkpoints" / "best" / f, tmp / "checkpoints" / "best" / f)
shutil.copyfile(a.config, tmp / "config.toml")
reports = {}
for split in ("test", "test_ood"):
    p = run / f"offline-{split}" / "offline.json"
    if p.exists():
        shutil.copyfile(p, tmp / f"offline-{split}.json")
        reports[split] = json.loads(p.read_text())
shutil.rmtree(out, ignore_errors=True)
tmp.rename(out)

if a.rescore:
    pb = a.phasebench or str(pathlib.Path(os.environ.get(
        "CARGO_TARGET_DIR", root / "target")) / "debug" / "phasebench")
    for split, old in list(reports.items()):
        with tempfile.TemporaryDirectory(dir=out) as work:
            done = subprocess.run([pb, "eval", "offline", "--data", os.path.abspath(a.rescore),
                                   "--split", split, "--embedder", f"tcn:models/{a.name}",
                                   "--out", work], cwd=root, capture_output=True, text=True)
            if done.returncode != 0:
                sys.exit(f"{out}: re-scoring split {split} failed (its CARD.md is not written; "
                         f"rerun with --force):\n{done.stderr}")
            new = json.loads((pathlib.Path(work) / "offline.json").read_text())
            if new["reference_sequence"] != old["reference_sequence"]:
                print(f"{out}/offline-{split}.json: reference-sequence numbers differ from "
                      f"{run}'s report (accuracy {old['reference_sequence']['accuracy']:.4f} -> "
                      f"{new['reference_sequence']['accuracy']:.4f})", file=sys.stderr)
            os.replace(pathlib.Path(work) / "offline.json", out / f"offline-{split}.json")
            reports[split] = new

rows = list(csv.DictReader((run / "metrics.csv").open()))
state = json.loads((run / "checkpoints" / "best" / "state.json").read_text())
wall = sum(float(r["epoch_s"]) for r in rows) / 60
sha = hashlib.sha256((out / "checkpoints" / "best" / "model.bpk").read_bytes()).hexdigest()
cfg = json.loads((run / "config.json").read_text())


def describe_objective(cfg, steps):
    """The objective as a card describes it."""
    objective = cfg.get("objective", "triplet")
    sequences = max(2, 3 * cfg["batch"] // 16)
    cycle = (f"temporal cycle consistency (temperature {cfg.get('cycle_temperature', 0.1):g}, "
             f"variance weight {cfg.get('cycle_variance_lambda', 0.001):g})")
    if objective == "cycle-consistency":
        return (f"trained with objective `cycle-consistency` ({cycle}), {steps} steps of "
                f"{sequences} complete sequences of distinct episodes")
    if objective == "triplet-cycle":
        return (f"trained with objective `triplet-cycle` (the triplet loss of sampler "
                f"`{cfg['sampler']}` plus {cfg.get('cycle_weight', 1.0):g} x {cycle}), {steps} "
                f"steps of {cfg['batch']} triplets and {sequences} complete sequences")
    return (f"trained with objective `{objective}`, sampler `{cfg['sampler']}`, "
            f"{steps} steps of {cfg['batch']} triplets")


lines = [
    f"# {a.name}",
    "",
    f"A {cfg['model']['name']} TCN ({cfg['model']['embedding']}-d, {cfg['model'].get('pooling', 'spatial-softmax')}) "
    + describe_objective(cfg, rows[-1]['steps'])
    + f", lr {cfg['lr']:g} ({cfg.get('lr_schedule', 'constant')})"
    + (f", {cfg['robot_anchor_fraction']:g} of the anchors from the robot's view"
       if cfg.get("robot_anchor_fraction", 0) > 0 else "")
    + (f", warm-started from `{cfg['init_from']}`'s best checkpoint" if cfg.get("init_from") else "")
    + ".",
    f"Best checkpoint: epoch {state['epoch']} (step {state['steps']}), chosen on validation "
    f"reference-sequence 1-NN accuracy {state['metrics']['val_ref_accuracy']:.3f}"
    + (f" among the epochs whose validation value-order correlation is at least "
       f"{cfg['best_min_voc']:g} (`best_min_voc`; this one's "
       f"{state['metrics'].get('val_voc', float('nan')):.3f}, distance tau "
       f"{state['metrics'].get('val_distance_tau', float('nan')):.3f})"
       if cfg.get("best_min_voc") is not None else "")
    + f". `model.bpk` SHA-256 `{sha}`.",
    "",
    "## Reproduce",
    "```sh",
    a.datagen,
    f"phasebench train --config models/{a.name}/config.toml --out runs/{a.name}",
    f"scripts/reproduce_model.sh models/{a.name} {cfg['data']}   # the same, compared with the shipped curve",
    "```",
    f"Training took {wall:.1f} min wall-clock (training and per-epoch validation) on the 2-core "
    "CPU machine (see lab/experiments for what shared it). Training is deterministic and "
    "independent of the thread count: the same data and config give the same metrics.csv. "
    "The learning curve is `metrics.csv` here (validation after every epoch; epoch 0 is the "
    "untrained network).",
    "",
    "## Held-out metrics (`phasebench eval offline`, never used for a choice)",
    "",
    "| split | episodes | reference-sequence 1-NN | within one phase | mean abs phase error | cross-episode 1-NN (all views) | cross-episode error | value-order correlation | distance tau |",
    "|---|---|---|---|---|---|---|---|---|",
]


for split, r in reports.items():
    rs, ce, vo = r["reference_sequence"], r["cross_episode"], r["value_order"]
    lines.append(f"| {split} | {r['episodes']} | {rs['accuracy']:.3f} | {within_one(rs['confusion']):.3f} | "
                 f"{rs['mean_abs_error']:.2f} | {ce['accuracy']:.3f} | {ce['mean_abs_error']:.2f} | "
                 f"{vo['voc']:.3f} | {distance_tau(vo):.2f} |")
digests = {r["embedder"].get("weights_sha256") for r in reports.values()} - {None}
if len(digests) == 1:
    lines += ["", f"Weights digest (SHA-256 of the tensors, the same for every byte-identical "
              f"retraining; `model.bpk`'s file hash is too only where the training numbered "
              f"its parameter ids): `{digests.pop()}`."]
lines += ["", "Use it: `phasebench eval run --suite SUITE --embedder tcn:models/" + a.name + " --out DIR`."]
card = out / "CARD.md.partial"
card.write_text("\n".join(lines) + "\n")
card.rename(out / "CARD.md")
print(f"wrote {out}")
