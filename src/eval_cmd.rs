//! `phasebench eval ...`

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Args, Subcommand};
use phasebench_eval::offline::{OfflineReport, evaluate};

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Offline progress metrics of an embedder on held-out episodes: reference-sequence 1-NN
    /// (and the view x view table), cross-episode 1-NN, alignment error and Kendall's tau,
    /// value-order correlation and distance-to-go curves, the confusion matrix.
    Offline(OfflineArgs),
}

#[derive(Debug, Args)]
pub struct OfflineArgs {
    /// Dataset directory, or URL (URL@REVISION) downloaded and verified into the cache.
    #[arg(long)]
    data: String,
    /// Split to evaluate on (held-out: test or test_ood).
    #[arg(long, default_value = "test")]
    split: String,
    /// Embedder: tcn:RUN (or tcn:RUN@latest), pixels (pixels:N), random-init (random-init:SEED),
    /// external:CMD (a program speaking the Arrow IPC protocol: benchmarks/external/README.md).
    #[arg(long)]
    embedder: String,
    /// Output directory; the report is OUT/offline.json.
    #[arg(long)]
    out: PathBuf,
    /// Replace an existing report.
    #[arg(long)]
    force: bool,
}

pub fn run(cmd: &EvalCommand) -> Result<ExitCode> {
    match cmd {
        EvalCommand::Offline(args) => offline(args),
    }
}

fn offline(args: &OfflineArgs) -> Result<ExitCode> {
    let path = args.out.join("offline.json");
    if path.exists() && !args.force {
        anyhow::bail!(
            "{}: already exists; pass --force to overwrite it",
            path.display()
        );
    }
    let data = crate::remote_cmd::resolve_data(&args.data)?;
    let image = phasebench_dataset::Dataset::open(&data)?.info().image;
    let (embedder, info) =
        phasebench_eval::embedder::load(&args.embedder, [image.height, image.width])?;
    let report = evaluate(&data, &args.split, embedder.as_ref(), info)?;
    phasebench_dataset::fsutil::create_dir_all(&args.out)?;
    phasebench_dataset::fsutil::write_json_atomic(&path, &report)?;
    print!("{}", summary(&report));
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
        "reference-sequence 1-NN (view {} vs view {}, {} pairs): accuracy {:.3}, mean |dphase| {:.3}\n",
        rs.query_view, rs.reference_view, rs.pairs, rs.accuracy, rs.mean_abs_error
    );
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
        "value-order correlation (view {}): {:.3} ({} of {} pairs undefined)\n",
        v.view, v.voc, v.voc_undefined, v.pairs
    );
    s
}
