//! The planner: a config's stages in the order they run, each this executable's command line
//! with its output directory and the stages it reads.

use std::path::{Path, PathBuf};

use phasebench_dataset::Task;

use super::config::PipelineConfig;

/// One stage: this executable with `args`, writing `output`.
#[derive(Debug, Clone)]
pub(super) struct Stage {
    pub(super) id: String,
    pub(super) args: Vec<String>,
    pub(super) output: PathBuf,
    pub(super) deps: Vec<String>,
    /// Resumable stages (training, closed-loop suites): what an interrupted run leaves (the
    /// latest checkpoint, the staging file), so that a rerun with the same fingerprint
    /// continues it with `--resume` (otherwise it starts over with `--force`).
    pub(super) resume_marker: Option<PathBuf>,
}

/// A path as a command-line argument.
fn path_arg(p: &Path) -> String {
    p.display().to_string()
}

/// The `--embedder` of a run's best checkpoint.
fn tcn_spec(run: &Path) -> String {
    phasebench_eval::embedder::EmbedderSpec::Tcn {
        run: run.to_path_buf(),
        latest: false,
    }
    .to_string()
}

/// The stages of a config, in the order they run.
pub(super) fn stages(cfg: &PipelineConfig) -> Vec<Stage> {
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
            d.task.as_str().into(),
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
        args.extend(["--out".into(), path_arg(&dir), "--force".into()]);
        v.push(Stage {
            id: format!("data-{name}"),
            args,
            output: dir,
            deps: vec![],
            resume_marker: None,
        });
    }
}

fn train_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>) {
    let out = &cfg.out;
    for t in &cfg.train {
        let dir = out.join("runs").join(&t.name);
        let sampler = t.sampler.as_str().to_string();
        let mut args = vec![
            "train".into(),
            "--data".into(),
            path_arg(&out.join("data").join(&t.data)),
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
        args.extend(["--out".into(), path_arg(&dir)]);
        let latest = phasebench_train::run_layout::checkpoint(
            &dir,
            phasebench_train::run_layout::Which::Latest,
        );
        v.push(Stage {
            id: format!("train-{}", t.name),
            args,
            output: dir,
            deps: vec![format!("data-{}", t.data)],
            resume_marker: Some(latest),
        });
    }
}

/// The embedders a task's stages evaluate: the baselines, the reference models, this config's
/// runs on the task's datasets; each with the stages it needs.
fn embedders(cfg: &PipelineConfig, task: Task) -> Vec<(String, Vec<String>)> {
    let out = &cfg.out;
    let mut e: Vec<(String, Vec<String>)> = cfg
        .eval
        .baselines
        .iter()
        .map(|b| (b.clone(), vec![]))
        .collect();
    if let Some(runs) = cfg.eval.reference_models.get(&task) {
        e.extend(runs.paths().iter().map(|run| (tcn_spec(run), vec![])));
    }
    for t in &cfg.train {
        if cfg.datasets[&t.data].task == task {
            e.push((
                tcn_spec(&out.join("runs").join(&t.name)),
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
        // Every suite loaded when the config was checked.
        let task = phasebench_benchmarks::suite::Suite::load(suite)
            .map(|x| x.spec.task)
            .expect("a suite the config check loaded");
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
            args.extend(["--out".into(), path_arg(&dir)]);
            let id = format!("eval-{suite}-{slug}");
            results_deps.push(id.clone());
            let marker =
                phasebench_benchmarks::run::staging::path_for(&dir.join("results.parquet"));
            v.push(Stage {
                id,
                args,
                output: dir,
                deps,
                resume_marker: Some(marker),
            });
        }
    }
    if let Some(split) = &cfg.eval.offline_split {
        for (name, d) in &cfg.datasets {
            for (spec, mut deps) in embedders(cfg, d.task) {
                let slug = phasebench_site::pages::slug(&spec);
                let dir = out.join("offline").join(name).join(&slug);
                deps.push(format!("data-{name}"));
                let args = vec![
                    "eval".into(),
                    "offline".into(),
                    "--data".into(),
                    path_arg(&out.join("data").join(name)),
                    "--split".into(),
                    split.clone(),
                    "--embedder".into(),
                    spec.clone(),
                    "--out".into(),
                    path_arg(&dir),
                    "--force".into(),
                ];
                let id = format!("offline-{name}-{slug}");
                results_deps.push(id.clone());
                v.push(Stage {
                    id,
                    args,
                    output: dir,
                    deps,
                    resume_marker: None,
                });
            }
        }
    }
    results_deps
}

/// `--runs RUN...` of the pipeline's own training runs (none without any): the runs the
/// leaderboard and the site may describe a row by, matched by checkpoint digest.
fn runs_args(cfg: &PipelineConfig) -> Vec<String> {
    if cfg.train.is_empty() {
        return Vec::new();
    }
    let mut args = vec!["--runs".to_string()];
    args.extend(
        cfg.train
            .iter()
            .map(|t| path_arg(&cfg.out.join("runs").join(&t.name))),
    );
    args
}

/// Leaderboard, scorecard, figures and site over everything the evaluation stages wrote.
fn report_stages(cfg: &PipelineConfig, v: &mut Vec<Stage>, results_deps: &[String]) {
    let out = &cfg.out;
    let results = [path_arg(&out.join("eval")), path_arg(&out.join("offline"))];
    // The leaderboard and the scorecard: the same results, bootstrap and runs.
    for command in ["leaderboard", "scorecard"] {
        let dir = out.join(command);
        let mut args = vec![command.to_string(), "--results".into()];
        args.extend(results.iter().cloned());
        args.extend([
            "--resamples".into(),
            cfg.leaderboard.resamples.to_string(),
            "--seed".into(),
            cfg.leaderboard.seed.to_string(),
            "--out".into(),
            path_arg(&dir),
            "--force".into(),
        ]);
        args.extend(runs_args(cfg));
        v.push(Stage {
            id: command.into(),
            args,
            output: dir,
            deps: results_deps.to_vec(),
            resume_marker: None,
        });
    }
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
            path_arg(&phasebench_train::run_layout::metrics(
                &out.join("runs").join(&t.name),
            ))
        }));
    }
    args.extend(runs_args(cfg));
    args.extend(["--out".into(), path_arg(&out.join("figures"))]);
    let mut deps = results_deps.to_vec();
    deps.extend(cfg.train.iter().map(|t| format!("train-{}", t.name)));
    v.push(Stage {
        id: "figures".into(),
        args,
        output: out.join("figures"),
        deps: deps.clone(),
        resume_marker: None,
    });
    let mut args = vec!["site".into(), "build".into(), "--results".into()];
    args.extend(results.iter().cloned());
    args.push("--data".into());
    args.extend(
        cfg.datasets
            .keys()
            .map(|n| path_arg(&out.join("data").join(n))),
    );
    args.extend(runs_args(cfg));
    args.extend([
        "--resamples".into(),
        cfg.leaderboard.resamples.to_string(),
        "--out".into(),
        path_arg(&out.join("site")),
        "--force".into(),
    ]);
    deps.extend(cfg.datasets.keys().map(|n| format!("data-{n}")));
    v.push(Stage {
        id: "site".into(),
        args,
        output: out.join("site"),
        deps,
        resume_marker: None,
    });
}
