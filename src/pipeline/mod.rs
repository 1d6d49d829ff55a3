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
//! missing) runs it again, a training run or closed-loop suite with `--resume` when an
//! interrupted run of the same command left a checkpoint or staging file. The config is checked whole before any work starts.

mod config;
mod exec;
mod plan;
mod record;

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;

use config::load_config;
use exec::{Runner, command_line, progress_bar, say};
use plan::stages;
use record::{complete_record, content_hash, fingerprint};

#[derive(Debug, Args)]
pub struct RunArgs {
    /// Pipeline config (configs/quickstart.toml, configs/paper.toml).
    config: PathBuf,
    /// Check the config and print the stages without running them.
    #[arg(long)]
    dry_run: bool,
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
    eprintln!(
        "scorecard:   {}",
        out.join("scorecard").join("scorecard.md").display()
    );
    eprintln!("figures:     {}", out.join("figures").display());
    eprintln!(
        "site:        {}",
        crate::site_cmd::file_url(&out.join("site").join("index.html"))
    );
    eprintln!("logs:        {}", out.join("logs").display());
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;

    use clap::Parser;

    use super::config::load_config;
    use super::exec::command_line;
    use super::plan::stages;
    use std::path::Path;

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
                let tails: &[&[&str]] = if st.resume_marker.is_some() {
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
