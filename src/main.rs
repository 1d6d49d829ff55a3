//! `phasebench`: the command-line tool. Parses arguments and dispatches into the crates; all the
//! work lives in the libraries.

mod datagen_cmd;
mod dataset_cmd;
mod eval_cmd;
mod leaderboard_cmd;
mod log_lines;
mod pipeline;
mod progress_cmd;
mod readout_cmd;
mod remote_cmd;
mod site_cmd;
mod train_cmd;
mod viz_cmd;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Visual task progress estimation for robotics.
#[derive(Debug, Parser)]
#[command(name = "phasebench", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Inspect, validate and create datasets (format v1).
    #[command(subcommand)]
    Dataset(dataset_cmd::DatasetCommand),
    /// Simulate, render and write a randomized multi-view dataset (counting or pouring).
    Datagen(datagen_cmd::DatagenArgs),
    /// Train a TCN embedder on a dataset (learning curves, checkpoints, --resume).
    Train(train_cmd::TrainArgs),
    /// Measure training-step throughput (compare with lab/pytorch/tcn_train_bench.py).
    TrainBench(train_cmd::TrainBenchArgs),
    /// Turn dataset episodes or MCAP episode logs into a rerun recording (.rrd or a viewer).
    Viz(viz_cmd::VizArgs),
    /// Evaluate embedders (offline progress metrics).
    #[command(subcommand)]
    Eval(eval_cmd::EvalCommand),
    /// Rank embedders: aggregate result files into per-suite tables with bootstrap intervals
    /// (JSON, Parquet, Markdown); `leaderboard verify FILE` checks a submission.
    Leaderboard(leaderboard_cmd::LeaderboardArgs),
    /// Check the paper's claims against held-out results: one row per claim, embedder and
    /// suite, with the value, its bootstrap interval, the paper's statement and a verdict
    /// (scorecard.json, scorecard.md).
    Scorecard(leaderboard_cmd::ScorecardArgs),
    /// Draw a figure (PNG and SVG) from result files or training metrics.
    Figure(site_cmd::FigureArgs),
    /// Build the static results site.
    #[command(subcommand)]
    Site(site_cmd::SiteCommand),
    /// Per-frame progress of an embedder on a dataset's episodes (phasebench or lerobot:DIR),
    /// written as LeRobot's lerobot.frame_signals v1 Parquet.
    Progress(progress_cmd::ProgressArgs),
    /// Train read-out heads on a run's frozen convolutions: its final feature maps cached once,
    /// heads (spatial softmax, softmax plus mass, flat MLP, summed density) trained on them with
    /// the triplet objective, chosen on validation and scored on held-out splits.
    Readout(readout_cmd::ReadoutArgs),
    /// Run an experiment pipeline from a TOML config (configs/quickstart.toml): datasets,
    /// training, benchmarks, leaderboard, figures and site; skips finished stages, resumes.
    Run(pipeline::RunArgs),
}

fn main() -> ExitCode {
    // Training steps and closed-loop batches reuse their large buffers instead of mapping
    // fresh pages every step (phasebench_train::kernels::alloc).
    phasebench_train::kernels::alloc::keep_freed_memory();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Dataset(cmd) => dataset_cmd::run(cmd),
        Command::Datagen(args) => datagen_cmd::run(args),
        Command::Train(args) => train_cmd::run(&args),
        Command::TrainBench(args) => train_cmd::bench(&args),
        Command::Viz(args) => viz_cmd::run(&args),
        Command::Readout(args) => readout_cmd::run(&args),
        Command::Eval(cmd) => eval_cmd::run(&cmd),
        Command::Leaderboard(args) => leaderboard_cmd::run(&args),
        Command::Scorecard(args) => leaderboard_cmd::scorecard(&args),
        Command::Figure(args) => site_cmd::figure(&args),
        Command::Site(cmd) => site_cmd::run(&cmd),
        Command::Progress(args) => progress_cmd::run(&args),
        Command::Run(args) => pipeline::run(&args),
    };
    match result {
        Ok(code) => code,
        Err(err) => {
            eprintln!("error: {}", render_error(&err));
            ExitCode::FAILURE
        }
    }
}

/// An error and its causes on one line, outermost first, like anyhow's `{:#}`, but a cause
/// whose text the line already ends with is not repeated: most of the workspace's typed errors
/// name their file and end their own message with their source (`path: source`) and also
/// expose it as `source()`, which `{:#}` would print a second time.
fn render_error(err: &anyhow::Error) -> String {
    let mut line = String::new();
    for cause in err.chain() {
        let text = cause.to_string();
        if line.ends_with(&text) {
            continue;
        }
        if !line.is_empty() {
            line.push_str(": ");
        }
        line.push_str(&text);
    }
    line
}

#[cfg(test)]
mod tests {
    use super::render_error;

    #[test]
    fn an_error_prints_each_cause_once() {
        // A typed error that includes its source in its message (the dataset crate's Io).
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "not a phasebench dataset");
        let typed = phasebench_dataset::DatasetError::io("data/x", io);
        let err = anyhow::Error::new(typed).context("re-scoring split test");
        assert_eq!(
            render_error(&err),
            "re-scoring split test: data/x: not a phasebench dataset"
        );
        // Causes that are not part of the message above them are all kept, in order.
        let err = anyhow::anyhow!("disk full")
            .context("writing a.json")
            .context("shipping");
        assert_eq!(render_error(&err), "shipping: writing a.json: disk full");
    }
}
