//! `phasebench readout ...`: read-out heads trained on a run's cached feature maps.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use phasebench_dataset::Dataset;
use phasebench_dataset::fsutil::{write_atomic, write_json_atomic};
use phasebench_train::data::SamplerKind;
use phasebench_train::inference::Embedder;
use phasebench_train::readout::{
    CacheStatus, FeatureMaps, HeadKind, HeadResult, Scores, Setting, StudyConfig, load_or_compute,
    own_head, train_head,
};
use phasebench_train::run_layout::Which;
use phasebench_train::training::{Objective, TrainConfig};
use serde::Serialize;

/// Which checkpoint of the run supplies the trunk.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
enum Checkpoint {
    Best,
    Latest,
}

#[derive(Debug, Args)]
pub struct ReadoutArgs {
    /// The training run whose convolutions (the trunk) are frozen.
    #[arg(long)]
    run: PathBuf,
    /// Its checkpoint.
    #[arg(long, value_enum, default_value_t = Checkpoint::Best)]
    checkpoint: Checkpoint,
    /// Dataset directory (default: the one the run trained on).
    #[arg(long)]
    data: Option<PathBuf>,
    /// The heads to train (default: every one).
    #[arg(long, value_enum, value_delimiter = ',')]
    heads: Vec<HeadKind>,
    /// Optimizer steps per head.
    #[arg(long, default_value_t = 2000)]
    steps: usize,
    /// Triplets per step.
    #[arg(long, default_value_t = 64)]
    batch: usize,
    /// Adam's learning rate (cosine-decayed over the steps).
    #[arg(long, default_value_t = 1e-3)]
    lr: f64,
    /// The heads' objective: triplet (the TCN's, label-free), cycle-consistency or
    /// triplet-cycle (label-free: the frame order of whole sequences), or phase-regression (a
    /// supervised probe of how much of the phase the trunk holds).
    #[arg(long, value_enum, default_value_t = Objective::Triplet)]
    objective: Objective,
    /// triplet-cycle: the cycle term's weight (default: the run's cycle_weight).
    #[arg(long)]
    cycle_weight: Option<f32>,
    /// Negatives of the triplet objective: random, adjacent, mixed or curriculum.
    #[arg(long, value_enum, default_value_t = SamplerKind::Random)]
    negatives: SamplerKind,
    /// Validate every this many steps.
    #[arg(long, default_value_t = 200)]
    eval_every: usize,
    /// Hidden units of flat-mlp, densities of density.
    #[arg(long, default_value_t = 128)]
    hidden: usize,
    /// VOC floor of the choice on validation (default: the run's best_min_voc).
    #[arg(long)]
    best_min_voc: Option<f64>,
    /// Seeds the heads and their triplets.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The split every choice is made on.
    #[arg(long, default_value = "val")]
    val_split: String,
    /// Held-out splits, scored once per head.
    #[arg(long, value_delimiter = ',', default_value = "test,test_ood")]
    splits: Vec<String>,
    /// Output directory: OUT/features/ caches the maps (reused by later studies of the same
    /// weights), OUT/results.{json,md} and OUT/curves.csv.
    #[arg(long)]
    out: PathBuf,
    /// Overwrite the results of an earlier study in OUT.
    #[arg(long)]
    force: bool,
}

/// `OUT/results.json`.
#[derive(Serialize)]
struct StudyResults<'a> {
    format: &'static str,
    run: &'a Path,
    checkpoint: &'static str,
    weights_sha256: String,
    data: &'a Path,
    dataset_sha256: &'a str,
    train_split: &'a str,
    val_split: &'a str,
    config: &'a StudyConfig,
    heads: &'a [HeadResult],
}

/// A progress bar over `len` of `what`, or without a terminal a line every tenth.
struct Progress {
    bar: ProgressBar,
    lines: bool,
    what: String,
    started: std::time::Instant,
}

impl Progress {
    fn new(len: usize, what: &str) -> Self {
        let bar = ProgressBar::new(len as u64);
        bar.set_style(
            ProgressStyle::with_template(&format!(
                "{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {what}, ETA {{eta}}"
            ))
            .expect("valid template"),
        );
        Self {
            bar,
            lines: crate::log_lines::wanted(),
            what: what.into(),
            started: std::time::Instant::now(),
        }
    }

    fn set(&self, done: usize) {
        self.bar.set_position(done as u64);
        let total = usize::try_from(self.bar.length().unwrap_or(0)).unwrap_or(usize::MAX);
        if self.lines && crate::log_lines::crosses_tenth(done, total) {
            eprintln!(
                "{done}/{total} {}, {:.0} s",
                self.what,
                self.started.elapsed().as_secs_f64()
            );
        }
    }

    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// The maps of `split`, cached under `dir`, with a line saying where they came from.
fn maps(
    dir: &Path,
    dataset: &Dataset,
    split: &str,
    digest: &str,
    embedder: &Embedder,
) -> Result<FeatureMaps> {
    let images = dataset.load_split(split)?;
    let progress = Progress::new(images.len(), &format!("{split} images"));
    let (maps, status) = load_or_compute(dir, split, digest, embedder, &images, |done, _| {
        progress.set(done);
    })?;
    progress.finish();
    match status {
        CacheStatus::Read => eprintln!("{split}: {} maps read from the cache", maps.len()),
        CacheStatus::Computed => eprintln!("{split}: {} maps computed", maps.len()),
        CacheStatus::Recomputed { why } => {
            eprintln!("{split}: {why}; {} maps computed again", maps.len());
        }
    }
    Ok(maps)
}

/// The study's options: the flags, and the run's margin, positives and VOC floor.
fn study_config(args: &ReadoutArgs, run: &TrainConfig) -> StudyConfig {
    StudyConfig {
        steps: args.steps,
        batch: args.batch,
        lr: args.lr,
        margin: run.margin,
        objective: args.objective,
        cycle: [
            run.cycle_temperature,
            run.cycle_variance_lambda,
            args.cycle_weight.unwrap_or(run.cycle_weight),
        ],
        negatives: args.negatives,
        positive_other_episode: run.positive_other_episode,
        eval_every: args.eval_every,
        best_min_voc: args.best_min_voc.or(run.best_min_voc),
        hidden: args.hidden,
        seed: args.seed,
    }
}

pub fn run(args: &ReadoutArgs) -> Result<ExitCode> {
    let results_path = args.out.join("results.json");
    if results_path.exists() && !args.force {
        bail!(
            "{}: a study is already there; pass --force to replace its results (the cached maps are kept)",
            results_path.display()
        );
    }
    let which = match args.checkpoint {
        Checkpoint::Best => Which::Best,
        Checkpoint::Latest => Which::Latest,
    };
    let embedder = Embedder::load(&args.run, which)
        .with_context(|| format!("--run {}", args.run.display()))?;
    let run_config = &embedder.config;
    let data = args.data.clone().unwrap_or_else(|| run_config.data.clone());
    let dataset = Dataset::open(&data).with_context(|| format!("--data {}", data.display()))?;
    let info = dataset.info();
    let robot_view = info
        .views
        .iter()
        .find(|v| v.is_robot_view)
        .map(|v| v.index)
        .with_context(|| format!("{}: the dataset has no robot view to score", data.display()))?;
    let setting = Setting {
        num_phases: info.num_phases,
        robot_view,
        embedding: embedder.dim(),
        softmax_temperature: run_config.model.softmax_temperature,
    };
    let config = study_config(args, run_config);
    let digest = dataset.manifest().content_sha256();
    let cache = args.out.join("features");
    let train_split = run_config.train_split.as_str();
    let train = maps(&cache, &dataset, train_split, &digest, &embedder)?;
    let val = maps(&cache, &dataset, &args.val_split, &digest, &embedder)?;
    let held: Vec<(String, FeatureMaps)> = args
        .splits
        .iter()
        .map(|s| Ok((s.clone(), maps(&cache, &dataset, s, &digest, &embedder)?)))
        .collect::<Result<_>>()?;
    let held: Vec<(&str, &FeatureMaps)> = held.iter().map(|(s, m)| (s.as_str(), m)).collect();
    let val = (args.val_split.as_str(), &val);

    let mut results = vec![own_head(&embedder, &setting, val, &held)?];
    let heads = if args.heads.is_empty() {
        HeadKind::ALL.to_vec()
    } else {
        args.heads.clone()
    };
    for kind in heads {
        let progress = Progress::new(config.steps, &format!("{} steps", kind.as_str()));
        let result = train_head(kind, &config, &setting, &train, val, &held, |step| {
            progress.set(step);
        })?;
        progress.finish();
        eprintln!(
            "{}: step {} chosen, val exact {:.3} VOC {:.3} ({:.0} s)",
            kind.as_str(),
            result.best_step,
            result.val.exact,
            result.val.voc,
            result.seconds
        );
        results.push(result);
    }

    let study = StudyResults {
        format: "phasebench-readout-study/1",
        run: &args.run,
        checkpoint: match which {
            Which::Best => "best",
            Which::Latest => "latest",
        },
        weights_sha256: embedder.weights_sha256(),
        data: &data,
        dataset_sha256: &digest,
        train_split,
        val_split: &args.val_split,
        config: &config,
        heads: &results,
    };
    write_atomic(
        &args.out.join("curves.csv"),
        curves_csv(&results).as_bytes(),
    )?;
    let table = table(&results, &args.splits);
    write_atomic(&args.out.join("results.md"), table.as_bytes())?;
    write_json_atomic(&results_path, &study)?;
    print!("{table}");
    eprintln!("wrote {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}

fn name(r: &HeadResult) -> &'static str {
    r.head.map_or("the run's own", HeadKind::as_str)
}

fn curves_csv(results: &[HeadResult]) -> String {
    let mut out = String::from(
        "head,step,train_loss,val_exact,val_within_one,val_mean_abs_error,val_voc,val_distance_tau\n",
    );
    for r in results {
        for p in &r.curve {
            let v = &p.val;
            let _ = writeln!(
                out,
                "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                name(r),
                p.step,
                p.train_loss,
                v.exact,
                v.within_one,
                v.mean_abs_error,
                v.voc,
                v.distance_tau
            );
        }
    }
    out
}

fn cells(s: &Scores) -> String {
    format!(
        "{:.3} | {:.3} | {:.3} | {:.2}",
        s.exact, s.within_one, s.voc, s.distance_tau
    )
}

/// The study's table: one row per head, the held-out splits' exact / within one / VOC /
/// distance τ at the chosen step, and the last step's exact and VOC on the first split.
fn table(results: &[HeadResult], splits: &[String]) -> String {
    let mut out = String::from("| head | parameters | chosen step | val exact / VOC |");
    for s in splits {
        let _ = write!(out, " {s} exact | within one | VOC | distance tau |");
    }
    out.push_str(" last step exact / VOC | seconds |\n|---|---|---|---|");
    out.push_str(&"---|---|---|---|".repeat(splits.len()));
    out.push_str("---|---|\n");
    for r in results {
        let _ = write!(
            out,
            "| {} | {} | {} | {:.3} / {:.3} |",
            name(r),
            r.parameters,
            r.best_step,
            r.val.exact,
            r.val.voc
        );
        for (_, s) in &r.held_out {
            let _ = write!(out, " {} |", cells(s));
        }
        let latest = r.held_out_latest.first().map_or_else(
            || "-".into(),
            |(_, s)| format!("{:.3} / {:.3}", s.exact, s.voc),
        );
        let _ = writeln!(out, " {latest} | {:.0} |", r.seconds);
    }
    out
}
