#!/usr/bin/env python3
"""Writes a complete training config (TOML, the fields of a run's config.json) for
lab/configs/: python3 lab/scripts/experiment_config.py NAME key=value ... > FILE.

Keys: data, sampler, objective, pooling, lr, lr_schedule, epochs, steps_per_epoch, batch,
positive_other_episode, positive_same_view, augment, seed, margin, adjacent_fraction,
curriculum_fraction, robot_anchor_fraction, cycle_temperature, cycle_variance_lambda,
cycle_weight, classification_temperature, conv_init, embedding, model (a preset name: paper, paper-gn, fast), group_norm
(channel groups of a group normalization after each convolution), channels (the six
convolutions' widths, comma-separated: "64,64,128,128,256,256"; the network is then named
"custom"), pools (the convolutions, 1-6, that a 2x2 max-pool follows, comma-separated: the
paper's "2,3,4,5"; "custom" too), init_from (a run to warm-start from), best_min_voc (the best checkpoint's floor on validation
VOC). Anything else is refused (the trainer refuses
unknown keys too)."""
import sys

PAPER_CONVS = [(32, 10, 1, False), (32, 3, 1, True), (64, 3, 1, True), (64, 3, 1, True),
               (128, 3, 1, True), (128, 3, 1, False)]

def main():
    name, *pairs = sys.argv[1:]
    c = dict(data="data/counting-64", train_split="train", val_split="val", sampler="random",
             margin=0.2, lr=1e-4, adam_epsilon=1e-8, batch=16, epochs=10, steps_per_epoch=100,
             positive_other_episode=0.0, positive_same_view=False, augment=False,
             val_triplets=512, seed=0, device="flex", objective="triplet",
             adjacent_fraction=0.5, curriculum_fraction=0.5, lr_schedule="constant",
             robot_anchor_fraction=0.0, cycle_temperature=0.1, cycle_variance_lambda=0.001,
             cycle_weight=1.0, classification_temperature=0.01)
    model = dict(name="paper", embedding=32, softmax_temperature=1.0, fc_bias=True,
                 conv_init="torch", pooling="spatial-softmax")
    convs = list(PAPER_CONVS)
    for kv in pairs:
        k, v = kv.split("=", 1)
        if k == "channels":
            widths = [int(w) for w in v.split(",")]
            if len(widths) != len(convs) or min(widths) < 1:
                sys.exit(f"channels={v!r}: {len(convs)} positive widths")
            convs = [(w, k_, s, p) for w, (_, k_, s, p) in zip(widths, convs)]
            model["name"] = "custom"
            continue
        if k == "pools":
            after = {int(i) for i in v.split(",") if i}
            if not after <= set(range(1, len(convs) + 1)):
                sys.exit(f"pools={v!r}: convolutions 1-{len(convs)}")
            convs = [(w, k_, s, i + 1 in after) for i, (w, k_, s, _) in enumerate(convs)]
            model["name"] = "custom"
            continue
        if k == "init_from":
            c["init_from"] = v
            continue
        if k == "best_min_voc":
            c["best_min_voc"] = float(v)
            continue
        if k == "model":
            if v not in ("paper", "paper-gn", "fast"):
                sys.exit(f"model={v!r}: paper, paper-gn or fast")
            model["name"] = v
            if v == "paper-gn":
                model.setdefault("group_norm", 8)
            if v == "fast":
                # ModelConfig::fast: a stride-2 first layer, no pool after layer 2.
                convs[0] = (convs[0][0], convs[0][1], 2, convs[0][3])
                convs[1] = (convs[1][0], convs[1][1], convs[1][2], False)
            continue
        if k == "group_norm":
            model["group_norm"] = int(v)
            continue
        target = model if k in ("pooling", "conv_init", "embedding") else c
        if k not in c and k not in model:
            sys.exit(f"unknown key {k!r}")
        old = target[k]
        target[k] = (v == "true") if isinstance(old, bool) else type(old)(v)
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return f'"{v}"'
        return repr(v)
    print(f"# {name}: written by lab/scripts/experiment_config.py; rerun with")
    print(f"#   phasebench train --config lab/configs/{name}.toml --out runs/{name}")
    for k, v in c.items():
        print(f"{k} = {val(v)}")
    print("\n[model]")
    for k, v in model.items():
        print(f"{k} = {val(v)}")
    for ch, k, s, p in convs:
        print(f"\n[[model.convs]]\nchannels = {ch}\nkernel = {k}\nstride = {s}\npool = {val(p)}")

if __name__ == "__main__":
    main()
