//! `phasebench eval ...`

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Subcommand};
use phasebench_dataset::source::DataSource;
use phasebench_eval::embedder::{EmbedderInfo, EmbedderSpec};
use phasebench_eval::offline::{OfflineReport, evaluate};

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Offline progress metrics of an embedder on held-out episodes: reference-sequence 1-NN
    /// (and the view x view table), cross-episode 1-NN, alignment error and Kendall's tau,
    /// value-order correlation and distance-to-go curves, the confusion matrix.
    Offline(OfflineArgs),
    /// Run a closed-loop benchmark suite (a built-in one such as counting-v3 or pouring-v4, or a
    /// spec file) with an embedder; writes one Parquet row per trial.
    Run(RunArgs),
    /// Where along the task offline reports err: per true phase, the reference-sequence 1-NN
    /// accuracy, the share within one phase, and the signed error's mean and standard
    /// deviation, with the error variance per remaining phase (counting: per object left).
    Phases(PhasesArgs),
}

#[derive(Debug, Args)]
pub struct PhasesArgs {
    /// Offline reports (OUT/offline.json of `eval offline`).
    #[arg(required = true)]
    reports: Vec<PathBuf>,
    /// Fewest remaining phases that the variance per remaining phase averages over (away from
    /// the task's end, where the phase range truncates the errors).
    #[arg(long, default_value_t = 2)]
    min_remaining: usize,
    /// Most remaining phases it averages over (away from the start).
    #[arg(long, default_value_t = 12)]
    max_remaining: usize,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Suite: a built-in id (the newest: counting-v3, counting-ood-v3, pouring-v4,
    /// pouring-tilted-v4; the same at 96 px: counting-96-v1, counting-ood-96-v1, pouring-96-v1,
    /// pouring-tilted-96-v1; counting-96-mean-v1 / pouring-96-mean-v1 with references averaged
    /// over ten demonstrations, counting-96-mean-looks-v1 with four looks per decision; an
    /// unknown id is refused with the list of all) or a spec file (benchmarks/suites/*.toml).
    #[arg(long)]
    suite: String,
    /// Embedder: tcn:RUN (a run directory, or a published run URL or URL@REVISION;
    /// tcn:RUN@latest),
    /// pixels (pixels:N), random-init (random-init:SEED), oracle, external:CMD.
    #[arg(long)]
    embedder: String,
    /// Output directory: OUT/results.parquet (one row per trial) and OUT/summary.json.
    #[arg(long)]
    out: PathBuf,
    /// Run only the first N tasks of each goal (a reduced suite, marked in every row).
    #[arg(long)]
    tasks_per_goal: Option<u32>,
    /// This machine's slice of the suite (with --num-shards): trial k of the selection runs on
    /// shard k % N; the shards' result files concatenate to the whole run.
    #[arg(long, requires = "num_shards")]
    shard_index: Option<u32>,
    /// Number of slices the suite is split into.
    #[arg(long, requires = "shard_index")]
    num_shards: Option<u32>,
    /// Write each trial as an MCAP rollout log here (`phasebench viz` opens them).
    #[arg(long)]
    log_rollouts: Option<PathBuf>,
    /// Trials in flight at once (render and embedding batch).
    #[arg(long, default_value_t = 16)]
    concurrency: usize,
    /// Worker threads for physics and planning (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Multisampling (4, as datagen; 1 for adapters without it).
    #[arg(long, default_value_t = 4)]
    msaa: u32,
    /// Replace existing results (and an interrupted run's staging file).
    #[arg(long, conflicts_with = "resume")]
    force: bool,
    /// Continue an interrupted run: the trials its staging file (OUT/results.partial.jsonl)
    /// holds are kept, the rest run. The suite, selection, embedder (and its weights), build and
    /// machine must be the run's own.
    #[arg(long)]
    resume: bool,
}

/// The frames an embedder scores (`eval offline`, `progress`): a phasebench dataset or a LeRobot
/// one.
#[derive(Debug, Clone, Args)]
pub struct DataArgs {
    /// Dataset directory, or URL (URL@REVISION) downloaded and verified into the cache, or
    /// lerobot:DIR, a LeRobot v3.0 dataset (scored without labels: Kendall's tau and the
    /// value-order correlation of the frame order).
    #[arg(long)]
    pub data: String,
    /// Split (phasebench: default test; for lerobot:DIR default every episode, else train, val
    /// or test: the dataset's own splits where its info.json names train and val, else the
    /// seeded rule by episode index that `train --data lerobot:DIR` uses).
    #[arg(long)]
    pub split: Option<String>,
    /// lerobot:DIR only: the seed of the seeded split rule (default: the one a `tcn:RUN`
    /// embedder trained on this data recorded, else 0).
    #[arg(long)]
    pub split_seed: Option<u64>,
    /// lerobot:DIR only: the camera feature (observation.images.NAME or NAME; default the only
    /// camera, or a phasebench export's robot view).
    #[arg(long)]
    pub camera: Option<String>,
    /// lerobot:DIR only: center-crop each frame to a square and resize it to this side (the
    /// resolution the embedder was trained at).
    #[arg(long, value_parser = clap::value_parser!(u32).range(phasebench_dataset::image::RESOLUTION_ARG_RANGE))]
    pub resize: Option<u32>,
}

impl DataArgs {
    /// The LeRobot dataset directory of `lerobot:DIR`, else `None` (after refusing the options
    /// that apply to LeRobot data only).
    pub fn lerobot(&self) -> Result<Option<PathBuf>> {
        if let DataSource::LeRobot(dir) = self.data.parse::<DataSource>()? {
            return Ok(Some(dir));
        }
        if self.camera.is_some() || self.resize.is_some() || self.split_seed.is_some() {
            anyhow::bail!("--camera, --resize and --split-seed apply to --data lerobot:DIR only");
        }
        Ok(None)
    }

    /// These options with the split seed of the run `embedder` names where none is given: a
    /// `tcn:RUN` trained on this LeRobot dataset (`dir`) by the seeded rule recorded its seed,
    /// so that `--split test` is the test split that run held out.
    pub fn with_run_split_seed(&self, dir: &Path, embedder: &str) -> Self {
        let mut out = self.clone();
        if out.split_seed.is_none()
            && let Some(seed) = run_split_seed(dir, embedder)
        {
            eprintln!("split seed {seed}: the one {embedder} was trained with");
            out.split_seed = Some(seed);
        }
        out
    }

    /// Loads the camera of a LeRobot dataset as these options ask.
    pub fn load_lerobot(&self, dir: &Path) -> Result<phasebench_dataset::lerobot::read::Imported> {
        use phasebench_dataset::lerobot::read::{ImportOptions, load};
        Ok(load(
            dir,
            &ImportOptions {
                cameras: self.camera.iter().cloned().collect(),
                split: self.split.clone(),
                split_seed: self
                    .split_seed
                    .unwrap_or(phasebench_dataset::lerobot::splits::DEFAULT_SPLIT_SEED),
                resize: self.resize,
            },
        )?)
    }
}

#[derive(Debug, Args)]
pub struct OfflineArgs {
    /// The data scored.
    #[command(flatten)]
    source: DataArgs,
    /// Embedder: tcn:RUN (a run directory, or a published run URL or URL@REVISION;
    /// tcn:RUN@latest),
    /// pixels (pixels:N), random-init (random-init:SEED),
    /// oracle (the ground-truth count), external:CMD (a program speaking the Arrow IPC
    /// protocol: benchmarks/external/README.md).
    #[arg(long)]
    embedder: String,
    /// Output directory; the report is OUT/offline.json.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing report.
    #[arg(long)]
    force: bool,
}

/// An `--embedder` argument, parsed, with a published run (`tcn:URL[@REVISION][@latest]`)
/// fetched and verified into the cache. Returns the spec to load and the name results record
/// (the spec as given).
pub(crate) fn resolve_embedder(given: &str) -> Result<(EmbedderSpec, String)> {
    let spec = given
        .parse::<EmbedderSpec>()?
        .resolve(crate::remote_cmd::resolve_data)?;
    Ok((spec, given.to_string()))
}

/// The seeded split rule's seed a local `tcn:RUN` recorded when it trained on the LeRobot
/// dataset `dir`; `None` for anything else.
fn run_split_seed(dir: &Path, embedder: &str) -> Option<u64> {
    use phasebench_dataset::lerobot::splits::SplitRule;
    let EmbedderSpec::Tcn { run, .. } = embedder.parse::<EmbedderSpec>().ok()? else {
        return None;
    };
    let text = std::fs::read_to_string(phasebench_train::run_layout::config(&run)).ok()?;
    let config: phasebench_train::training::TrainConfig = serde_json::from_str(&text).ok()?;
    let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    };
    match config.lerobot?.recorded?.rule {
        SplitRule::Seeded { seed } if same(&config.data, dir) => Some(seed),
        _ => None,
    }
}

/// [`resolve_embedder`], then the embedder loaded for images of `size` (`[H, W]`).
pub(crate) fn load_embedder(
    given: &str,
    size: [u32; 2],
) -> Result<(Box<dyn phasebench_eval::embedder::Embedder>, EmbedderInfo)> {
    let (spec, name) = resolve_embedder(given)?;
    Ok(phasebench_eval::embedder::load_named(&spec, &name, size)?)
}

pub fn run(cmd: &EvalCommand) -> Result<ExitCode> {
    match cmd {
        EvalCommand::Offline(args) => offline(args),
        EvalCommand::Run(args) => run_suite(args),
        EvalCommand::Phases(args) => phases(args),
    }
}

fn phases(args: &PhasesArgs) -> Result<ExitCode> {
    if args.min_remaining > args.max_remaining {
        anyhow::bail!(
            "--min-remaining {} exceeds --max-remaining {}",
            args.min_remaining,
            args.max_remaining
        );
    }
    for path in &args.reports {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let report = OfflineReport::from_json(&text)
            .map_err(|e| anyhow::anyhow!("{}: not an offline report: {e}", path.display()))?;
        print!(
            "{}",
            phase_table(&report, args.min_remaining..=args.max_remaining)
        );
        println!("({})\n", path.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The per-phase table of one report (Markdown), and its variance per remaining phase over
/// `remaining`.
fn phase_table(r: &OfflineReport, remaining: std::ops::RangeInclusive<usize>) -> String {
    use phasebench_dataset::Task;
    let rs = &r.reference_sequence;
    let left = match r.task {
        Task::Counting => "objects left",
        Task::Pouring => "phases left",
    };
    let n = rs.confusion.len();
    let mut s = format!(
        "embedder {} on {} split {} (view {} vs view {}, {} pairs)\n\n\
         | phase | {left} | frames | 1-NN accuracy | within one | mean abs dphase | mean dphase | sd dphase |\n\
         |---|---|---|---|---|---|---|---|\n",
        r.embedder.name, r.dataset, r.split, rs.query_view, rs.reference_view, rs.pairs
    );
    for p in rs.per_phase() {
        s += &format!(
            "| {} | {} | {} | {:.3} | {:.3} | {:.2} | {:+.2} | {:.2} |\n",
            p.phase,
            p.remaining(n),
            p.frames,
            p.accuracy,
            p.within_one,
            p.mean_abs_error,
            p.mean_error,
            p.sd_error
        );
    }
    let signed = rs.phases_remaining(remaining.clone());
    #[expect(clippy::cast_precision_loss, reason = "16 phases")]
    let mean_signed = signed.iter().map(|p| p.mean_error).sum::<f64>() / signed.len() as f64;
    s += &format!(
        "\n{left} {}-{}: mean dphase {mean_signed:+.3}, error variance per {} {:.3}\n",
        remaining.start(),
        remaining.end(),
        left.trim_end_matches(" left").trim_end_matches('s'),
        rs.variance_per_remaining_phase(remaining.clone())
    );
    s
}

#[expect(clippy::cast_precision_loss, reason = "trial counts far below 2^52")]
fn run_suite(args: &RunArgs) -> Result<ExitCode> {
    use phasebench_benchmarks::run::{RunOptions, format_summary, run_suite};
    use phasebench_benchmarks::suite::{Selection, Suite};
    let suite = Suite::load(&args.suite)?;
    let selection = Selection {
        tasks_per_goal: args.tasks_per_goal,
        shard_index: args.shard_index.unwrap_or(0),
        num_shards: args.num_shards.unwrap_or(1),
    };
    let total = suite.trials(selection)?.len();
    let (embedder, embedder_name) = resolve_embedder(&args.embedder)?;
    let options = RunOptions {
        selection,
        embedder,
        embedder_name,
        concurrency: args.concurrency,
        threads: args
            .threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from)),
        msaa: args.msaa,
        git_commit: env!("PHASEBENCH_GIT_COMMIT").to_string(),
        log_rollouts: args.log_rollouts.clone(),
        mode: phasebench_dataset::RunMode::from_flags(args.force, args.resume),
    };
    eprintln!(
        "{} ({}, sha256 {}): {total} trials with {}",
        suite.spec.id,
        suite.source,
        &suite.sha256[..12],
        args.embedder
    );
    let bar = indicatif::ProgressBar::new(total as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {pos}/{len} trials, {msg}, ETA {eta}",
        )
        .expect("valid template"),
    );
    let started = std::time::Instant::now();
    let lines = crate::log_lines::wanted();
    // The first call says how many trials an interrupted run had finished (0 for a new run).
    let mut resumed = None;
    let output = run_suite(&suite, &options, &args.out, &mut |done, total| {
        bar.set_position(done as u64);
        let Some(resumed) = resumed else {
            resumed = Some(done);
            if done > 0 {
                bar.suspend(|| {
                    eprintln!(
                        "resuming: {done} of {total} trials finished before the interruption"
                    );
                });
            }
            return;
        };
        let elapsed = started.elapsed().as_secs_f64().max(1e-9);
        let rate = (done - resumed) as f64 / elapsed;
        bar.set_message(format!("{rate:.2} trials/s"));
        if lines && crate::log_lines::crosses_tenth(done, total) {
            eprintln!(
                "{done}/{total} trials, {rate:.2} trials/s, {elapsed:.0} s, ETA {:.0} s",
                (total - done) as f64 / rate.max(1e-9)
            );
        }
    })?;
    bar.finish_and_clear();
    for w in &output.warnings {
        eprintln!("warning: {w}");
    }
    print!("{}", format_summary(suite.spec.task, &output.summary));
    eprintln!(
        "wrote {} and {}",
        output.results.display(),
        output.summary_path.display()
    );
    if let Some(dir) = &args.log_rollouts {
        eprintln!(
            "rollout logs in {}: `phasebench viz {}/<log>.mcap --out rollout.rrd`",
            dir.display(),
            dir.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

fn offline(args: &OfflineArgs) -> Result<ExitCode> {
    let path = args.out.join("offline.json");
    if path.exists() && !args.force {
        anyhow::bail!(
            "{}: already exists; pass --force to overwrite it",
            path.display()
        );
    }
    if let Some(dir) = args.source.lerobot()? {
        return offline_lerobot(args, &dir, &path);
    }
    let data = crate::remote_cmd::resolve_data(&args.source.data)?;
    let image = phasebench_dataset::Dataset::open(&data)?.info().image;
    let (embedder, info) = load_embedder(&args.embedder, [image.height, image.width])?;
    let split = args.source.split.as_deref().unwrap_or("test");
    let report = evaluate(&data, split, embedder.as_ref(), info)?;
    phasebench_dataset::fsutil::create_dir_all(&args.out)?;
    phasebench_dataset::fsutil::write_json_atomic(&path, &report)?;
    print!("{}", summary(&report));
    eprintln!("wrote {}", path.display());
    Ok(ExitCode::SUCCESS)
}

/// `eval offline --data lerobot:DIR`: the label-free report of one camera.
fn offline_lerobot(args: &OfflineArgs, dir: &Path, path: &Path) -> Result<ExitCode> {
    let imported = args
        .source
        .with_run_split_seed(dir, &args.embedder)
        .load_lerobot(dir)?;
    let size = [imported.frames.height, imported.frames.width];
    let (embedder, info) = load_embedder(&args.embedder, size)?;
    let report = phasebench_eval::offline::evaluate_sequences(
        &imported,
        &dir.display().to_string(),
        args.source.split.as_deref(),
        embedder.as_ref(),
        info,
    )?;
    phasebench_dataset::fsutil::create_dir_all(&args.out)?;
    phasebench_dataset::fsutil::write_json_atomic(path, &report)?;
    let (a, v) = (&report.alignment, &report.value_order);
    println!(
        "embedder {} on {} ({}, camera {}, {} episodes, {} frames, {}x{} px, {} task(s))",
        report.embedder.name,
        report.dataset,
        report.source,
        report.camera,
        report.episodes,
        report.frames,
        report.image[1],
        report.image[0],
        report.tasks.len()
    );
    println!(
        "alignment: Kendall tau {:.3}, error {:.3} ({} of {} pairs undefined)",
        a.kendall_tau, a.alignment_error, a.tau_undefined, a.pairs
    );
    println!(
        "value-order correlation: {:.3} ({} of {} pairs undefined)",
        v.voc, v.voc_undefined, v.pairs
    );
    eprintln!("wrote {}", path.display());
    Ok(ExitCode::SUCCESS)
}

/// The report's headline numbers, one per line.
fn summary(r: &OfflineReport) -> String {
    let rs = &r.reference_sequence;
    let mut s = format!(
        "embedder {} on {} split {} ({} episodes, {} phases)\n",
        r.embedder.name, r.dataset, r.split, r.episodes, r.num_phases
    );
    s += &format!(
        "reference-sequence 1-NN (view {} vs view {}, {} pairs): accuracy {:.3}, mean |dphase| {:.3}, within one phase {:.3}\n",
        rs.query_view,
        rs.reference_view,
        rs.pairs,
        rs.accuracy,
        rs.mean_abs_error,
        rs.within_one()
    );
    let mut sets: Vec<&[u16]> = r
        .mean_reference
        .iter()
        .map(|m| m.query_views.as_slice())
        .collect();
    sets.dedup();
    for set in sets {
        s += &if set == [r.robot_view] {
            "against the mean of k demonstrations (robot view; accuracy / mean |dphase|):"
                .to_string()
        } else {
            format!("queries averaged over views {set:?}, against the mean of k demonstrations:")
        };
        for m in r.mean_reference.iter().filter(|m| m.query_views == set) {
            s += &format!(
                " k={} {:.3} / {:.3};",
                m.demonstrations, m.nn.accuracy, m.nn.mean_abs_error
            );
        }
        s.pop();
        s += "\n";
    }
    s += &format!(
        "cross-episode 1-NN (all views): accuracy {:.3}, mean |dphase| {:.3}\n",
        r.cross_episode.accuracy, r.cross_episode.mean_abs_error
    );
    for a in &r.alignment {
        s += &format!(
            "alignment view {}: error {:.3}, Kendall tau {:.3} ({} of {} pairs undefined)\n",
            a.view, a.alignment_error, a.kendall_tau, a.tau_undefined, a.pairs
        );
    }
    let v = &r.value_order;
    s += &format!(
        "value-order correlation (view {}): {:.3} ({} of {} pairs undefined); distance tau {:.3} (Kendall's tau of the mean distance to the goal frame against the phase: -1 when it falls at every phase)\n",
        v.view,
        v.voc,
        v.voc_undefined,
        v.pairs,
        v.distance_tau()
    );
    s
}
