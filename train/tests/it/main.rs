//! Training end to end on a small generated counting dataset: it learns, and `--resume` after a
//! kill continues the same curve (issue #4).

use std::path::Path;

use phasebench_dataset::WriterOptions;
use phasebench_dataset::fixture::FixtureConfig;
use phasebench_train::data::SamplerKind;
use phasebench_train::inference::Embedder;
use phasebench_train::model::{ModelConfig, Pooling};
use phasebench_train::run_layout::Which;
use phasebench_train::training::{
    LrSchedule, Objective, RunMode, TrainConfig, TrainError, TrainProgress, read_metrics, train,
};

#[cfg(feature = "wgpu")]
mod wgpu;

/// Writes the procedural fixture of `config` to `root`.
fn write_fixture(root: &Path, config: &FixtureConfig) {
    phasebench_dataset::fixture::write_fixture(root, config, WriterOptions::default()).unwrap();
}

fn dataset(root: &Path) {
    let config = FixtureConfig {
        train_episodes: 6,
        val_episodes: 3,
        resolution: 24,
        seed: 3,
        ..FixtureConfig::default()
    };
    write_fixture(root, &config);
}

fn config(data: &Path, sampler: SamplerKind, epochs: usize) -> TrainConfig {
    let mut c = TrainConfig::new(data.to_path_buf(), sampler);
    c.model = ModelConfig::small();
    c.batch = 8;
    c.epochs = epochs;
    c.steps_per_epoch = 25;
    c.lr = 3e-3;
    c.val_triplets = 256;
    c.seed = 1;
    c
}

/// The fixture the learning test trains on: 4 objects (5 phases, objects drawn larger), 32 px,
/// 48 training and 16 validation episodes, each with its own floor, colours and lighting.
fn learnable_dataset(root: &Path) {
    let config = FixtureConfig {
        train_episodes: 48,
        val_episodes: 16,
        resolution: 32,
        seed: 3,
        objects: 4,
    };
    write_fixture(root, &config);
}

#[test]
fn a_short_run_learns_phases() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    learnable_dataset(&data);
    let run = dir.path().join("run");
    // The paper's network and sampler with the reference models' schedule (lr 3e-4, cosine),
    // 250 steps of 16 triplets (about 50 s on 2 cores).
    let mut c = TrainConfig::new(data.clone(), SamplerKind::Random);
    c.batch = 16;
    c.epochs = 5;
    c.steps_per_epoch = 50;
    c.lr = 3e-4;
    c.lr_schedule = LrSchedule::Cosine;
    c.val_triplets = 512;
    c.seed = 1;
    let summary = train(&c, &run, RunMode::New, |_| {}).unwrap();
    let m = &summary.metrics;
    assert_eq!(m.len(), 6, "epoch 0 (untrained) + 5 epochs");
    let (untrained, trained) = (&m[0], m.last().unwrap());
    eprintln!("untrained {untrained:?}\ntrained {trained:?}");
    // Seeded, so every run on one kernel path gives the same; the paths round differently and
    // a run this short ends where its rounding led it. Measured (issue #23, AMD AVX2 machine),
    // untrained: val loss 0.200, violation 1.000, reference-sequence 1-NN 0.212 / error 1.68
    // phases (chance 0.2), frame 1-NN 0.241 / 1.54. Trained, AVX2 kernels (weight gradient on
    // the panels) / GEMM / portable: val loss 0.094 / 0.094 / 0.091, violation 0.529 / 0.547 /
    // 0.521, reference-sequence 1-NN 0.288 / 0.275 / 0.289 with error 1.35 / 1.37 / 1.33.
    // The frame 1-NN over 16 episodes swings with the rounding (0.253 / 0.363 / 0.366, error
    // 1.27 / 1.01 / 0.99) and is not asserted; before the panels the AVX2 path gave 0.422.
    assert!(
        trained.val_loss < 0.6 * untrained.val_loss,
        "{untrained:?} -> {trained:?}"
    );
    assert!(
        trained.val_violation_rate < untrained.val_violation_rate - 0.25,
        "{untrained:?} -> {trained:?}"
    );
    assert!(
        trained.val_ref_accuracy > untrained.val_ref_accuracy + 0.05,
        "{untrained:?} -> {trained:?}"
    );
    assert!(
        trained.val_ref_phase_error < 0.85 * untrained.val_ref_phase_error,
        "{untrained:?} -> {trained:?}"
    );
    // The checkpoints load back into an embedder that gives unit vectors, deterministically.
    let embedder = Embedder::load(&run, Which::Best).unwrap();
    let split = phasebench_dataset::Dataset::open(&data)
        .unwrap()
        .load_split("val")
        .unwrap();
    let e = embedder.embed(&split, &[0, 1, 2]);
    assert_eq!(e.len(), 3 * 32);
    assert_eq!(e, embedder.embed(&split, &[0, 1, 2]));
    let norm: f32 = e[..32].iter().map(|v| v * v).sum();
    assert!((norm - 1.0).abs() < 1e-4);
    // An existing run is not overwritten.
    assert!(matches!(
        train(
            &config(&data, SamplerKind::Random, 4),
            &run,
            RunMode::New,
            |_| {}
        ),
        Err(TrainError::Config(_))
    ));
    // A resumed run must keep the configuration it was started with.
    assert!(matches!(
        train(
            &config(&data, SamplerKind::Random, 4),
            &run,
            RunMode::Resume,
            |_| {}
        ),
        Err(TrainError::Config(m)) if m.contains("different configuration")
    ));
}

/// Issue #12's recipe (`random` negatives, lr 3e-4 with cosine decay) against the one before it
/// (lr 1e-4 throughout, which trained the 2026-12-14 checkpoints), same steps, data and seed: the
/// learning test's fixture, where each episode has its own look. (Half the positives from
/// another episode at the same phase, tried here as well, collapsed the embedding: spread 4e-6,
/// violation rate 1.0.)
#[test]
fn the_recipe_beats_the_old_one_on_the_fixture() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    learnable_dataset(&data);
    let run = |name: &str, f: &dyn Fn(&mut TrainConfig)| {
        let mut c = TrainConfig::new(data.clone(), SamplerKind::Random);
        c.batch = 16;
        c.epochs = 3;
        c.steps_per_epoch = 50;
        c.lr = 1e-4;
        c.val_triplets = 512;
        c.seed = 1;
        f(&mut c);
        let m = train(&c, &dir.path().join(name), RunMode::New, |_| {})
            .unwrap()
            .metrics;
        m.last().unwrap().clone()
    };
    let old = run("old", &|_| {});
    let new = run("new", &|c| {
        c.lr = 3e-4;
        c.lr_schedule = LrSchedule::Cosine;
    });
    eprintln!("old {old:?}\nnew {new:?}");
    assert!(
        new.val_nn_accuracy > old.val_nn_accuracy
            && new.val_nn_phase_error < old.val_nn_phase_error,
        "old {old:?}\nnew {new:?}"
    );
}

#[test]
fn every_sampler_trains_without_error() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    for sampler in [
        SamplerKind::Adjacent,
        SamplerKind::SemiHard,
        SamplerKind::Hard,
        SamplerKind::Npairs,
        SamplerKind::Curriculum,
        SamplerKind::Mixed,
    ] {
        let mut c = config(&data, sampler, 1);
        c.steps_per_epoch = 3;
        let m = train(&c, &dir.path().join(sampler.as_str()), RunMode::New, |_| {})
            .unwrap()
            .metrics;
        // Every sampler's batches reach the optimizer: three steps were taken and they moved
        // the network (its validation embedding differs from the untrained one's).
        let (untrained, trained) = (&m[0], m.last().unwrap());
        assert_eq!((trained.epoch, trained.steps), (1, 3), "{sampler:?}");
        assert!(
            trained.val_spread != untrained.val_spread && trained.val_loss != untrained.val_loss,
            "{sampler:?}: the network did not move: {untrained:?} -> {trained:?}"
        );
    }
    // Temporal cycle consistency: whole sequences of distinct episodes, every ordered pair.
    let mut c = config(&data, SamplerKind::Random, 1);
    c.steps_per_epoch = 3;
    c.objective = Objective::CycleConsistency;
    let m = train(&c, &dir.path().join("cycle"), RunMode::New, |_| {})
        .unwrap()
        .metrics;
    let (untrained, last) = (&m[0], m.last().unwrap());
    assert_eq!(last.steps, 3);
    assert!(
        last.val_spread != untrained.val_spread && last.train_loss.is_finite(),
        "cycle consistency: {untrained:?} -> {last:?}"
    );
    let mut bad = c.clone();
    bad.cycle_temperature = 0.0;
    let e = train(&bad, &dir.path().join("cycle-bad"), RunMode::New, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("cycle_temperature"), "{e}");
    // Both in one step: the first step's triplets are the triplet objective's (same seed, same
    // start), and the cycle term is added on top with its weight.
    let first_loss = |objective: Objective, weight: f32, name: &str| {
        let mut c = config(&data, SamplerKind::Random, 1);
        c.steps_per_epoch = 1;
        c.objective = objective;
        c.cycle_weight = weight;
        let m = train(&c, &dir.path().join(name), RunMode::New, |_| {})
            .unwrap()
            .metrics;
        assert!(m[1].val_spread != m[0].val_spread, "{name}: did not move");
        m[1].train_loss
    };
    let triplet = first_loss(Objective::Triplet, 1.0, "first-triplet");
    let both = first_loss(Objective::TripletCycle, 1.0, "first-both");
    let both2 = first_loss(Objective::TripletCycle, 2.0, "first-both2");
    // The cycle term at its flat start is about 1 (1 + lambda ln(1/t^2) ...).
    let cycle = both - triplet;
    assert!(cycle > 0.3, "{triplet} {both}");
    assert!(
        ((both2 - triplet) - 2.0 * cycle).abs() < 1e-4 * (1.0 + cycle),
        "weight 2: {triplet} {both} {both2}"
    );
    let mut bad = c.clone();
    bad.objective = Objective::TripletCycle;
    bad.cycle_weight = -1.0;
    let e = train(&bad, &dir.path().join("both-bad"), RunMode::New, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("cycle_weight"), "{e}");
}

#[test]
fn the_supervised_ceilings_train() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    // The regression, with average pooling and a cosine schedule.
    let mut c = config(&data, SamplerKind::Random, 1);
    c.steps_per_epoch = 3;
    c.objective = Objective::PhaseRegression;
    c.model.pooling = Pooling::Average;
    c.lr_schedule = LrSchedule::Cosine;
    let m = train(&c, &dir.path().join("supervised"), RunMode::New, |_| {})
        .unwrap()
        .metrics;
    let (untrained, last) = (&m[0], m.last().unwrap());
    assert_eq!(last.steps, 3);
    assert!(
        last.val_spread != untrained.val_spread && last.train_loss < 4.0,
        "{untrained:?} -> {last:?}"
    ); // The nearest-prototype ceiling: it trains, and a temperature of zero is refused by name.
    c.objective = Objective::PhaseClassification;
    c.model.pooling = Pooling::SpatialSoftmax;
    let m = train(&c, &dir.path().join("classification"), RunMode::New, |_| {})
        .unwrap()
        .metrics;
    let (untrained, last) = (&m[0], m.last().unwrap());
    assert!(
        last.val_spread != untrained.val_spread && last.train_loss.is_finite(),
        "{untrained:?} -> {last:?}"
    );
    c.classification_temperature = 0.0;
    let e = train(
        &c,
        &dir.path().join("classification-bad"),
        RunMode::New,
        |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("classification_temperature"), "{e}");
}

#[test]
fn experiment_configs_parse_and_unknown_keys_are_refused() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../lab/configs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "toml") {
            let c = TrainConfig::from_toml_file(&path)
                .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert_eq!(c.model.convs.len(), 6, "{}", path.display());
            n += 1;
        }
    }
    assert!(n >= 2, "{n} configs in {}", dir.display());
    let tmp = tempfile::tempdir().unwrap();
    let bad = tmp.path().join("bad.toml");
    let good = std::fs::read_to_string(dir.join("count-sup-average.toml")).unwrap();
    std::fs::write(&bad, good.replace("margin = ", "margn = ")).unwrap();
    let e = TrainConfig::from_toml_file(&bad).unwrap_err().to_string();
    assert!(e.contains("bad.toml") && e.contains("margn"), "{e}");
    std::fs::write(
        &bad,
        good.replace("pooling = \"average\"", "pooling = \"sum\""),
    )
    .unwrap();
    let e = TrainConfig::from_toml_file(&bad).unwrap_err().to_string();
    assert!(e.contains("sum"), "{e}");
}

#[test]
fn resume_after_a_kill_continues_the_same_curve() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let mut c = config(&data, SamplerKind::Adjacent, 3);
    c.steps_per_epoch = 8;
    let straight = dir.path().join("straight");
    train(&c, &straight, RunMode::New, |_| {}).unwrap();

    let killed = dir.path().join("killed");
    let crash = std::panic::catch_unwind(|| {
        train(&c, &killed, RunMode::New, |p| {
            if let TrainProgress::Step {
                epoch: 2, step: 5, ..
            } = p
            {
                panic!("killed mid-epoch");
            }
        })
    });
    assert!(crash.is_err());
    assert_eq!(
        read_metrics(&killed).unwrap().len(),
        2,
        "epochs 0 and 1 were recorded before the kill"
    );
    // The checkpoint names the kernels it was trained on; a resume on others is refused by
    // the checkpoint's name (their rounding differs), and nothing is lost.
    let state_file = killed.join("checkpoints/latest/state.json");
    let state = std::fs::read_to_string(&state_file).unwrap();
    let kernels = phasebench_train::kernels::direct::describe();
    let recorded = format!("\"kernels\": \"{kernels}\"");
    assert!(state.contains(&recorded), "{state}");
    std::fs::write(
        &state_file,
        state.replace(&recorded, "\"kernels\": \"elsewhere\""),
    )
    .unwrap();
    let err = train(&c, &killed, RunMode::Resume, |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("state.json") && err.contains("PHASEBENCH_KERNELS=elsewhere"),
        "{err}"
    );
    std::fs::write(&state_file, &state).unwrap();
    train(&c, &killed, RunMode::Resume, |_| {}).unwrap();
    // The resumed run ends in the straight run's checkpoint, byte for byte.
    for f in ["latest/model.bpk", "latest/optimizer.bpk", "best/model.bpk"] {
        let read = |run: &Path| std::fs::read(run.join("checkpoints").join(f)).unwrap();
        assert!(read(&straight) == read(&killed), "{f}: resumed != straight");
    }
    let (a, b) = (
        read_metrics(&straight).unwrap(),
        read_metrics(&killed).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!((x.epoch, x.steps), (y.epoch, y.steps));
        for (u, v) in [
            (x.train_loss, y.train_loss),
            (x.val_loss, y.val_loss),
            (x.val_violation_rate, y.val_violation_rate),
            (x.val_nn_accuracy, y.val_nn_accuracy),
        ] {
            assert!(
                (u.is_nan() && v.is_nan()) || (u - v).abs() < 1e-6,
                "epoch {}: {x:?} vs {y:?}",
                x.epoch
            );
        }
    }
}

#[test]
fn two_identical_trainings_have_one_weights_digest() {
    // issue #24: the weights digest names the weights that ran, and another seed's weights
    // have another. The checkpoint files are byte-identical too: burn draws parameter ids at
    // random and burn writes the optimizer's state in hash-map order, so the network numbers
    // its parameters and the optimizer's state is written in name order.
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    let mut c = config(&data, SamplerKind::Random, 1);
    c.steps_per_epoch = 2;
    let digest = |c: &TrainConfig, name: &str| {
        let run = dir.path().join(name);
        train(c, &run, RunMode::New, |_| {}).unwrap();
        let files: Vec<Vec<u8>> = ["best/model.bpk", "latest/model.bpk", "latest/optimizer.bpk"]
            .iter()
            .map(|f| std::fs::read(run.join("checkpoints").join(f)).unwrap())
            .collect();
        (
            Embedder::load(&run, Which::Best).unwrap().weights_sha256(),
            files,
        )
    };
    let (a, a_files) = digest(&c, "a");
    let (b, b_files) = digest(&c, "b");
    assert_eq!(a, b);
    assert_eq!(a.len(), 64);
    assert!(a_files.iter().all(|f| !f.is_empty()));
    for (name, (x, y)) in ["best/model.bpk", "latest/model.bpk", "latest/optimizer.bpk"]
        .iter()
        .zip(a_files.iter().zip(&b_files))
    {
        assert!(x == y, "{name} differs between two identical trainings");
    }
    c.seed += 1;
    let (other, _) = digest(&c, "other");
    assert_ne!(a, other);
}

#[test]
fn a_training_run_does_not_depend_on_the_thread_count() {
    // Issue #23: every kernel splits work across threads (images, output rows, channel
    // blocks) in ways that change no value, so one, two and three threads train the same
    // weights and write the same curve (all but its timing columns); the group-normalized
    // variant too (its norm splits by (image, group) and by plane).
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    dataset(&data);
    for group_norm in [None, Some(2)] {
        let mut c = config(&data, SamplerKind::Random, 2);
        c.steps_per_epoch = 3;
        c.model.group_norm = group_norm;
        let run = |threads: usize| {
            let out = dir.path().join(format!("threads-{threads}-{group_norm:?}"));
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| train(&c, &out, RunMode::New, |_| {}).unwrap());
            let curve: Vec<_> = read_metrics(&out)
                .unwrap()
                .into_iter()
                .map(|m| {
                    [
                        m.train_loss,
                        m.val_loss,
                        m.val_violation_rate,
                        m.val_nn_accuracy,
                        m.val_ref_accuracy,
                        m.val_spread,
                    ]
                    .map(f64::to_bits)
                })
                .collect();
            (
                Embedder::load(&out, Which::Best).unwrap().weights_sha256(),
                curve,
            )
        };
        let one = run(1);
        assert_eq!(one.1.len(), 3, "epochs 0, 1 and 2");
        assert!(run(2) == one, "two threads, group norm {group_norm:?}");
        assert!(run(3) == one, "three threads, group norm {group_norm:?}");
    }
}
