//! `phasebench run CONFIG.toml`: an experiment pipeline from one config.
//!
//! Stages, in order: datasets (`datagen`), training runs (`train`), closed-loop suites for every
//! embedder (`eval run`: baselines, reference models, the runs), offline metrics on each
//! dataset's held-out split (`eval offline`), then `leaderboard`, `figure all` and `site build`.
//! Every stage is this same executable run with the arguments it prints, its output in its own
//! directory under the config's `out` and its log in `OUT/logs/<stage>.log`.
//!
//! A finished stage writes `OUT/.stages/<stage>.json`: a fingerprint of its command and of the
//! files of the stages it reads, and the SHA-256 of every file it wrote. A later run skips a stage whose
//! record matches (and says so); anything else (no record, another config, a file changed or
//! missing) runs it again, a training run with `--resume` when an interrupted run of the same
//! command left a checkpoint. The config is checked whole before any work starts.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode, Stdio};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use phasebench_dataset::Task;
use phasebench_train::data::SamplerKind;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Pipeline config (configs/quickstart.toml, configs/paper.toml).
    config: PathBuf,
    /// Check the config and print the stages without running them.
    #[arg(long)]
    dry_run: bool,
}

/// A pipeline config. Unknown keys are refused.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct PipelineConfig {
    /// Name, for the report.
    name: String,
    /// Output directory (relative paths: to the working directory).
    out: PathBuf,
    /// Datasets by name.
    datasets: BTreeMap<String, DatasetConfig>,
    /// Training runs.
    #[serde(default)]
    train: Vec<TrainConfig>,
    /// Evaluation.
    eval: EvalConfig,
    /// Leaderboard options.
    #[serde(default)]
    leaderboard: LeaderboardConfig,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct DatasetConfig {
    task: Task,
    episodes: u32,
    #[serde(default)]
    ood_episodes: u32,
    resolution: u32,
    seed: u64,
    #[serde(default)]
    msaa: Option<u32>,
    /// The world version to generate (`phasebench datagen --world-version`; default the
    /// newest). Keep it the suites' `world_version`, so that models trained on the dataset are
    /// benchmarked in the worlds they were trained on.
    #[serde(default)]
    world_version: Option<u32>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct TrainConfig {
    name: String,
    /// A key of `datasets`.
    data: String,
    sampler: SamplerKind,
    epochs: usize,
    steps_per_epoch: usize,
    seed: u64,
    #[serde(default)]
    conv_init: Option<String>,
    #[serde(default)]
    lr: Option<f64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct EvalConfig {
    /// Closed-loop suites (built-in ids).
    suites: Vec<String>,
    /// Trials per goal (a reduced run); absent: the full suites.
    #[serde(default)]
    tasks_per_goal: Option<u32>,
    /// Embedders every suite runs (oracle, pixels, random-init, ...).
    baselines: Vec<String>,
    /// Reference runs by task (`counting = "models/tcn-counting-64"`).
    #[serde(default)]
    reference_models: BTreeMap<String, PathBuf>,
    /// Held-out split of the offline metrics (none: no offline stage).
    #[serde(default)]
    offline_split: Option<String>,
    /// Trials in flight.
    #[serde(default)]
    concurrency: Option<usize>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct LeaderboardConfig {
    #[serde(default = "default_resamples")]
    resamples: usize,
    #[serde(default)]
    seed: u64,
}

fn default_resamples() -> usize {
    phasebench_benchmarks::leaderboard::DEFAULT_RESAMPLES
}

impl Default for LeaderboardConfig {
    fn default() -> Self {
        Self {
            resamples: default_resamples(),
            seed: 0,
        }
    }
}

/// One stage: this executable with `args`, writing `output`.
#[derive(Debug, Clone)]
struct Stage {
    id: String,
    args: Vec<String>,
    output: PathBuf,
    deps: Vec<String>,
    /// Training: may continue an interrupted run with `--resume`.
    resumable: bool,
}

/// What a finished stage left: `OUT/.stages/<id>.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct StageRecord {
    fingerprint: String,
    command: String,
    files: BTreeMap<String, String>,
    seconds: f64,
}

fn task_name(t: Task) -> &'static str {
    match t {
        Task::Counting => "counting",
        Task::Pouring => "pouring",
    }
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Reads and checks the config; every error names the file and the key.
fn load_config(path: &Path) -> Result<PipelineConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let cfg: PipelineConfig =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    check_datasets(&cfg)
        .and_then(|()| check_train(&cfg))
        .and_then(|()| check_eval(&cfg))
        .map_err(|(key, why)| anyhow::anyhow!("{}: {key}: {why}", path.display()))?;
    Ok(cfg)
}

/// A key of the config and what is wrong with it.
type Invalid = (String, String);

fn check_datasets(cfg: &PipelineConfig) -> Result<(), Invalid> {
    if cfg.datasets.is_empty() {
        return Err(("datasets".into(), "at least one dataset is needed".into()));
    }
    for (name, d) in &cfg.datasets {
        if d.episodes < 4 {
            return Err((
                format!("datasets.{name}.episodes"),
                format!(
                    "{}: at least 4 (train, val and test need episodes)",
                    d.episodes
                ),
            ));
        }
        if !(16..=1024).contains(&d.resolution) {
            return Err((
                format!("datasets.{name}.resolution"),
                format!("{}: 16 to 1024 pixels", d.resolution),
            ));
        }
        if let Some(w) = d.world_version
            && let Err(e) = phasebench_datagen::WorldVersion::try_from(w)
        {
            return Err((format!("datasets.{name}.world_version"), e));
        }
        if let Some(m) = d.msaa
            && m != 1
            && m != 4
        {
            return Err((format!("datasets.{name}.msaa"), format!("{m}: 1 or 4")));
        }
    }
    Ok(())
}

fn check_train(cfg: &PipelineConfig) -> Result<(), Invalid> {
    let mut names = std::collections::BTreeSet::new();
    for (i, t) in cfg.train.iter().enumerate() {
        if !cfg.datasets.contains_key(&t.data) {
            return Err((
                format!("train[{i}].data"),
                format!(
                    "{:?} is not a dataset of this config ({})",
                    t.data,
                    cfg.datasets.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            ));
        }
        if !names.insert(t.name.clone()) || t.name.is_empty() || t.name.contains('/') {
            return Err((
                format!("train[{i}].name"),
                format!("{:?}: names must be unique, non-empty, without '/'", t.name),
            ));
        }
        if t.epochs == 0 || t.steps_per_epoch == 0 {
            return Err((
                format!("train[{i}]"),
                "epochs and steps_per_epoch must be at least 1".into(),
            ));
        }
    }
    Ok(())
}

fn check_eval(cfg: &PipelineConfig) -> Result<(), Invalid> {
    for (i, id) in cfg.eval.suites.iter().enumerate() {
        let suite = phasebench_benchmarks::suite::Suite::load(id)
            .map_err(|e| (format!("eval.suites[{i}]"), e.to_string()))?;
        // Models trained on a dataset are benchmarked in the worlds they were trained on.
        for (name, d) in cfg
            .datasets
            .iter()
            .filter(|(_, d)| d.task == suite.spec.task)
        {
            let version = d
                .world_version
                .unwrap_or(phasebench_datagen::WORLD_VERSION.number());
            if version != suite.spec.world_version {
                return Err((
                    format!("datasets.{name}.world_version"),
                    format!(
                        "{version}{}, but suite {id} (eval.suites[{i}]) is defined on world version {}: set world_version = {} or use a suite of world version {version}",
                        if d.world_version.is_none() {
                            " (the default)"
                        } else {
                            ""
                        },
                        suite.spec.world_version,
                        suite.spec.world_version
                    ),
                ));
            }
        }
        if let Some(n) = cfg.eval.tasks_per_goal
            && (n == 0 || n > suite.spec.trials_per_goal)
        {
            return Err((
                "eval.tasks_per_goal".into(),
                format!(
                    "{n}: {id} has 1 to {} tasks per goal",
                    suite.spec.trials_per_goal
                ),
            ));
        }
    }
    for (i, b) in cfg.eval.baselines.iter().enumerate() {
        b.parse::<phasebench_eval::embedder::EmbedderSpec>()
            .map_err(|e| (format!("eval.baselines[{i}]"), e.to_string()))?;
    }
    for (task, run) in &cfg.eval.reference_models {
        if task != "counting" && task != "pouring" {
            return Err((
                format!("eval.reference_models.{task}"),
                "keys are tasks: counting or pouring".into(),
            ));
        }
        if !phasebench_train::run_layout::is_run(run) {
            return Err((
                format!("eval.reference_models.{task}"),
                format!(
                    "{}: not a training run (no config.json and checkpoints/ there)",
                    run.display()
                ),
            ));
        }
    }
    if let Some(split) = &cfg.eval.offline_split
        && !["test", "test_ood", "val"].contains(&split.as_str())
    {
        return Err((
            "eval.offline_split".into(),
            format!("{split:?}: test, test_ood or val"),
        ));
    }
    if cfg.leaderboard.resamples == 0 {
        return Err(("leaderboard.resamples".into(), "at least 1".into()));
    }
    Ok(())
}

/// The stages of a config, in the order they run.
fn stages(cfg: &PipelineConfig) -> Vec<Stage> {
    let mut v = Vec::new();
    data_stages(cfg, &mut v);
    train_stages(cfg, &mut v);
    let results_deps = eval_stages(cfg, &mut v);
    report_stages(cfg, &mut v, &results_deps);
    v
}

fn data_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>) {
    let out = &cfg.out;
    for (name, d) in &cfg.datasets {
        let dir = out.join("data").join(name);
        let mut args = vec![
            "datagen".into(),
            "--task".into(),
            task_name(d.task).into(),
            "--episodes".into(),
            d.episodes.to_string(),
            "--ood-episodes".into(),
            d.ood_episodes.to_string(),
            "--resolution".into(),
            d.resolution.to_string(),
            "--seed".into(),
            d.seed.to_string(),
        ];
        if let Some(m) = d.msaa {
            args.extend(["--msaa".into(), m.to_string()]);
        }
        if let Some(w) = d.world_version {
            args.extend(["--world-version".into(), w.to_string()]);
        }
        args.extend(["--out".into(), s(&dir), "--force".into()]);
        v.push(Stage {
            id: format!("data-{name}"),
            args,
            output: dir,
            deps: vec![],
            resumable: false,
        });
    }
}

fn train_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>) {
    let out = &cfg.out;
    for t in &cfg.train {
        let dir = out.join("runs").join(&t.name);
        let sampler = serde_json::to_value(t.sampler)
            .ok()
            .and_then(|x| x.as_str().map(str::to_string))
            .unwrap_or_default();
        let mut args = vec![
            "train".into(),
            "--data".into(),
            s(&out.join("data").join(&t.data)),
            "--sampler".into(),
            sampler,
            "--epochs".into(),
            t.epochs.to_string(),
            "--steps-per-epoch".into(),
            t.steps_per_epoch.to_string(),
            "--seed".into(),
            t.seed.to_string(),
        ];
        if let Some(c) = &t.conv_init {
            args.extend(["--conv-init".into(), c.clone()]);
        }
        if let Some(lr) = t.lr {
            args.extend(["--lr".into(), lr.to_string()]);
        }
        args.extend(["--out".into(), s(&dir)]);
        v.push(Stage {
            id: format!("train-{}", t.name),
            args,
            output: dir,
            deps: vec![format!("data-{}", t.data)],
            resumable: true,
        });
    }
}

/// The embedders a task's stages evaluate: the baselines, the reference model, this config's
/// runs on the task's datasets; each with the stages it needs.
fn embedders(cfg: &PipelineConfig, task: &str) -> Vec<(String, Vec<String>)> {
    let out = &cfg.out;
    let mut e: Vec<(String, Vec<String>)> = cfg
        .eval
        .baselines
        .iter()
        .map(|b| (b.clone(), vec![]))
        .collect();
    if let Some(run) = cfg.eval.reference_models.get(task) {
        e.push((format!("tcn:{}", run.display()), vec![]));
    }
    for t in &cfg.train {
        if task_name(cfg.datasets[&t.data].task) == task {
            e.push((
                format!("tcn:{}", s(&out.join("runs").join(&t.name))),
                vec![format!("train-{}", t.name)],
            ));
        }
    }
    e
}

/// The closed-loop and offline stages; returns their ids.
fn eval_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>) -> Vec<String> {
    let out = &cfg.out;
    let mut results_deps = Vec::new();
    for suite in &cfg.eval.suites {
        let task = phasebench_benchmarks::suite::Suite::load(suite)
            .map_or("counting", |x| task_name(x.spec.task));
        for (spec, deps) in embedders(cfg, task) {
            let slug = phasebench_site::pages::slug(&spec);
            let dir = out.join("eval").join(suite).join(&slug);
            let mut args = vec![
                "eval".into(),
                "run".into(),
                "--suite".into(),
                suite.clone(),
                "--embedder".into(),
                spec.clone(),
            ];
            if let Some(n) = cfg.eval.tasks_per_goal {
                args.extend(["--tasks-per-goal".into(), n.to_string()]);
            }
            if let Some(c) = cfg.eval.concurrency {
                args.extend(["--concurrency".into(), c.to_string()]);
            }
            args.extend(["--out".into(), s(&dir), "--force".into()]);
            let id = format!("eval-{suite}-{slug}");
            results_deps.push(id.clone());
            v.push(Stage {
                id,
                args,
                output: dir,
                deps,
                resumable: false,
            });
        }
    }
    if let Some(split) = &cfg.eval.offline_split {
        for (name, d) in &cfg.datasets {
            for (spec, mut deps) in embedders(cfg, task_name(d.task)) {
                let slug = phasebench_site::pages::slug(&spec);
                let dir = out.join("offline").join(name).join(&slug);
                deps.push(format!("data-{name}"));
                let args = vec![
                    "eval".into(),
                    "offline".into(),
                    "--data".into(),
                    s(&out.join("data").join(name)),
                    "--split".into(),
                    split.clone(),
                    "--embedder".into(),
                    spec.clone(),
                    "--out".into(),
                    s(&dir),
                    "--force".into(),
                ];
                let id = format!("offline-{name}-{slug}");
                results_deps.push(id.clone());
                v.push(Stage {
                    id,
                    args,
                    output: dir,
                    deps,
                    resumable: false,
                });
            }
        }
    }
    results_deps
}

/// Leaderboard, figures and site over everything the evaluation stages wrote.
fn report_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>, results_deps: &[String]) {
    let out = &cfg.out;
    let results = [s(&out.join("eval")), s(&out.join("offline"))];
    let lb = out.join("leaderboard");
    let mut args = vec!["leaderboard".into(), "--results".into()];
    args.extend(results.iter().cloned());
    args.extend([
        "--resamples".into(),
        cfg.leaderboard.resamples.to_string(),
        "--seed".into(),
        cfg.leaderboard.seed.to_string(),
        "--out".into(),
        s(&lb),
        "--force".into(),
    ]);
    v.push(Stage {
        id: "leaderboard".into(),
        args,
        output: lb,
        deps: results_deps.to_vec(),
        resumable: false,
    });
    let mut args = vec![
        "figure".into(),
        "all".into(),
        "--skip-missing".into(),
        "--force".into(),
        "--results".into(),
    ];
    args.extend(results.iter().cloned());
    if !cfg.train.is_empty() {
        args.push("--metrics".into());
        args.extend(cfg.train.iter().map(|t| {
            s(&phasebench_train::run_layout::metrics(
                &out.join("runs").join(&t.name),
            ))
        }));
    }
    args.extend(["--out".into(), s(&out.join("figures"))]);
    let mut deps = results_deps.to_vec();
    deps.extend(cfg.train.iter().map(|t| format!("train-{}", t.name)));
    v.push(Stage {
        id: "figures".into(),
        args,
        output: out.join("figures"),
        deps: deps.clone(),
        resumable: false,
    });
    let mut args = vec!["site".into(), "build".into(), "--results".into()];
    args.extend(results.iter().cloned());
    args.push("--data".into());
    args.extend(cfg.datasets.keys().map(|n| s(&out.join("data").join(n))));
    if !cfg.train.is_empty() {
        args.push("--runs".into());
        args.extend(cfg.train.iter().map(|t| s(&out.join("runs").join(&t.name))));
    }
    args.extend([
        "--resamples".into(),
        cfg.leaderboard.resamples.to_string(),
        "--out".into(),
        s(&out.join("site")),
        "--force".into(),
    ]);
    deps.extend(cfg.datasets.keys().map(|n| format!("data-{n}")));
    v.push(Stage {
        id: "site".into(),
        args,
        output: out.join("site"),
        deps,
        resumable: false,
    });
}

/// Every file under `dir` with its SHA-256, by `/`-separated path relative to `dir` (the
/// dataset format's own walk and streamed hash; a dataset's `manifest.json`, derived from its
/// other files, is left out).
fn hash_tree(dir: &Path) -> Result<BTreeMap<String, String>> {
    use phasebench_dataset::manifest::{hash_file, list_files};
    if !dir.is_dir() {
        return Ok(BTreeMap::new());
    }
    list_files(dir)?
        .into_iter()
        .map(|rel| {
            let (_, sha) = hash_file(&dir.join(&rel))?;
            Ok((rel, sha))
        })
        .collect()
}

fn fingerprint(stage: &Stage, done: &BTreeMap<String, String>) -> String {
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    for a in &stage.args {
        h.update(a.as_bytes());
        h.update([0]);
    }
    for d in &stage.deps {
        h.update(d.as_bytes());
        h.update(done.get(d).map_or("", String::as_str).as_bytes());
    }
    hex::encode(h.finalize())
}

fn record_path(out: &Path, id: &str) -> PathBuf {
    out.join(".stages").join(format!("{id}.json"))
}

/// The record of a stage whose fingerprint matches and whose files are as it left them.
fn complete_record(out: &Path, stage: &Stage, fp: &str) -> Result<Option<StageRecord>> {
    let Ok(text) = std::fs::read_to_string(record_path(out, &stage.id)) else {
        return Ok(None);
    };
    let Ok(rec) = serde_json::from_str::<StageRecord>(&text) else {
        return Ok(None);
    };
    let ok =
        rec.fingerprint == fp && !rec.files.is_empty() && hash_tree(&stage.output)? == rec.files;
    Ok(ok.then_some(rec))
}

/// What later stages see of a finished one: the hash of its files.
fn content_hash(files: &BTreeMap<String, String>) -> String {
    let mut h = Sha256::new();
    for (path, sha) in files {
        h.update(path.as_bytes());
        h.update([0]);
        h.update(sha.as_bytes());
    }
    hex::encode(h.finalize())
}

fn command_line(args: &[String]) -> String {
    let quote = |a: &String| {
        if a.contains(' ') || a.is_empty() {
            format!("'{a}'")
        } else {
            a.clone()
        }
    };
    format!(
        "phasebench {}",
        args.iter().map(quote).collect::<Vec<_>>().join(" ")
    )
}

/// A line above the progress bar (on a terminal) or on stderr (in logs and pipes).
fn say(bar: &indicatif::ProgressBar, tty: bool, line: &str) {
    if tty {
        bar.println(line);
    } else {
        eprintln!("{line}");
    }
}

fn progress_bar(len: usize, tty: bool) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(len as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:24} {pos}/{len} stages | {prefix}: {wide_msg}",
        )
        .expect("valid template"),
    );
    if tty {
        bar.enable_steady_tick(std::time::Duration::from_millis(200));
    } else {
        bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    bar
}

/// Where a stage runs: the pipeline's output, this executable, the display.
struct Runner<'a> {
    out: &'a Path,
    exe: PathBuf,
    bar: indicatif::ProgressBar,
    tty: bool,
}

impl Runner<'_> {
    /// Runs one stage (continuing an interrupted training run of the same fingerprint) and
    /// records it.
    fn execute(&self, st: &Stage, fp: &str, label: &str) -> Result<StageRecord> {
        let mut stage_args = st.args.clone();
        let partial = self.out.join(".stages").join(format!("{}.started", st.id));
        if st.resumable {
            let same = std::fs::read_to_string(&partial).is_ok_and(|f| f == fp);
            if same
                && phasebench_train::run_layout::checkpoint(
                    &st.output,
                    phasebench_train::inference::Which::Latest,
                )
                .is_dir()
            {
                stage_args.push("--resume".into());
            } else {
                stage_args.push("--force".into());
            }
        }
        std::fs::write(&partial, fp)
            .with_context(|| format!("{}: cannot write", partial.display()))?;
        let _ = std::fs::remove_file(record_path(self.out, &st.id));
        say(
            &self.bar,
            self.tty,
            &format!("{label} run {}: {}", st.id, command_line(&stage_args)),
        );
        let t0 = Instant::now();
        let log_path = self.out.join("logs").join(format!("{}.log", st.id));
        run_stage(&self.exe, &stage_args, &log_path, &self.bar).with_context(|| {
            format!(
                "stage {} failed (log: {}); rerun the same command to resume",
                st.id,
                log_path.display()
            )
        })?;
        let rec = StageRecord {
            fingerprint: fp.to_string(),
            command: command_line(&stage_args),
            files: hash_tree(&st.output)?,
            seconds: t0.elapsed().as_secs_f64(),
        };
        if rec.files.is_empty() {
            bail!(
                "stage {}: wrote nothing into {}",
                st.id,
                st.output.display()
            );
        }
        phasebench_dataset::fsutil::write_json_atomic(&record_path(self.out, &st.id), &rec)?;
        let _ = std::fs::remove_file(&partial);
        say(
            &self.bar,
            self.tty,
            &format!("      done {} in {:.1} s", st.id, rec.seconds),
        );
        Ok(rec)
    }
}

pub fn run(args: &RunArgs) -> Result<ExitCode> {
    let cfg = load_config(&args.config)?;
    let stages = stages(&cfg);
    let out = &cfg.out;
    if args.dry_run {
        for st in &stages {
            println!("{}: {}", st.id, command_line(&st.args));
        }
        return Ok(ExitCode::SUCCESS);
    }
    phasebench_dataset::fsutil::create_dir_all(&out.join(".stages"))?;
    phasebench_dataset::fsutil::create_dir_all(&out.join("logs"))?;
    let tty = std::io::stderr().is_terminal();
    let runner = Runner {
        out,
        exe: std::env::current_exe().context("cannot find the phasebench executable")?,
        bar: progress_bar(stages.len(), tty),
        tty,
    };
    let started = Instant::now();
    // Per finished stage, the hash of its files: a stage's fingerprint includes those of the
    // stages it reads, so new upstream outputs rerun it.
    let mut fingerprints: BTreeMap<String, String> = BTreeMap::new();
    let (mut ran, mut skipped) = (0, 0);
    for (i, st) in stages.iter().enumerate() {
        let fp = fingerprint(st, &fingerprints);
        let label = format!("[{}/{}]", i + 1, stages.len());
        runner.bar.set_prefix(st.id.clone());
        let rec = if let Some(rec) = complete_record(out, st, &fp)? {
            say(
                &runner.bar,
                tty,
                &format!("{label} skip {}: complete (record and files match)", st.id),
            );
            skipped += 1;
            rec
        } else {
            ran += 1;
            runner.execute(st, &fp, &label)?
        };
        fingerprints.insert(st.id.clone(), content_hash(&rec.files));
        runner.bar.inc(1);
    }
    runner.bar.finish_and_clear();
    let md = out.join("leaderboard").join("leaderboard.md");
    println!("{}", std::fs::read_to_string(&md).unwrap_or_default());
    eprintln!(
        "{}: {} stages ({ran} run, {skipped} skipped as complete) in {:.1} s",
        cfg.name,
        stages.len(),
        started.elapsed().as_secs_f64()
    );
    eprintln!("leaderboard: {}", md.display());
    eprintln!("figures:     {}", out.join("figures").display());
    eprintln!(
        "site:        {}",
        crate::site_cmd::file_url(&out.join("site").join("index.html"))
    );
    eprintln!("logs:        {}", out.join("logs").display());
    Ok(ExitCode::SUCCESS)
}

/// Runs one stage, its stdout and stderr into `log`, the last line it printed shown on `bar`.
fn run_stage(exe: &Path, args: &[String], log: &Path, bar: &indicatif::ProgressBar) -> Result<()> {
    let mut file =
        std::fs::File::create(log).with_context(|| format!("{}: cannot create", log.display()))?;
    writeln!(file, "$ {}", command_line(args))?;
    let mut child = Command::new(exe)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {}", exe.display()))?;
    let stdout = child.stdout.take().context("no stdout")?;
    let stderr = child.stderr.take().context("no stderr")?;
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let tx2 = tx.clone();
    let a = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let b = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx2.send(line);
        }
    });
    let mut tail: Vec<String> = Vec::new();
    for line in rx {
        writeln!(file, "{line}")?;
        let shown: String = line.chars().take(100).collect();
        bar.set_message(shown);
        tail.push(line);
        if tail.len() > 20 {
            tail.remove(0);
        }
    }
    let _ = a.join();
    let _ = b.join();
    let status = child.wait()?;
    if !status.success() {
        bail!(
            "{} exited with {status}; its last lines:\n{}",
            command_line(args),
            tail.join("\n")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use clap::Parser;

    use super::*;

    /// The shipped pipeline configs load, and every stage they plan is a command line this
    /// binary accepts (as the runner calls it: resumable stages with `--resume` or `--force`),
    /// whose dependencies are earlier stages and whose output is its own.
    #[test]
    fn shipped_configs_plan_command_lines_the_cli_accepts() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for name in ["quickstart.toml", "paper.toml"] {
            let cfg = load_config(&root.join("configs").join(name)).unwrap();
            let plan = stages(&cfg);
            assert!(plan.len() > 5, "{name}: {} stages", plan.len());
            let (mut ids, mut outputs) = (BTreeSet::new(), BTreeSet::new());
            for st in &plan {
                let tails: &[&[&str]] = if st.resumable {
                    &[&["--resume"], &["--force"]]
                } else {
                    &[&[]]
                };
                for tail in tails {
                    let argv = std::iter::once("phasebench".to_string())
                        .chain(st.args.iter().cloned())
                        .chain(tail.iter().map(|t| (*t).to_string()));
                    if let Err(e) = crate::Cli::try_parse_from(argv) {
                        panic!("{name}: stage {}: {}: {e}", st.id, command_line(&st.args));
                    }
                }
                for dep in &st.deps {
                    assert!(
                        ids.contains(dep),
                        "{name}: {} needs {dep}, planned later",
                        st.id
                    );
                }
                assert!(
                    ids.insert(st.id.clone()),
                    "{name}: stage id {} twice",
                    st.id
                );
                assert!(
                    outputs.insert(st.output.clone()),
                    "{name}: {} writes {} as another stage does",
                    st.id,
                    st.output.display()
                );
            }
        }
    }
}
