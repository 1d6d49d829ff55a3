//! `phasebench viz`: episodes as a rerun recording.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use phasebench_viz::{EpisodeView, Recorder, RolloutView, Sink};

#[derive(Debug, Args)]
pub struct VizArgs {
    /// Dataset directories (with --episode), MCAP episode logs (`episodes/<split>/episode-N.mcap`)
    /// or MCAP rollout logs (`phasebench eval run --log-rollouts`). Several open side by side.
    #[arg(required = true)]
    sources: Vec<PathBuf>,
    /// Episode ids to show from each dataset source (repeatable; default: the first episode).
    #[arg(long)]
    episode: Vec<u64>,
    /// Write the recording to this `.rrd` file.
    #[arg(long, required_unless_present = "connect", conflicts_with = "connect")]
    out: Option<PathBuf>,
    /// Stream to a running viewer instead, e.g. rerun+http://127.0.0.1:9876/proxy.
    #[arg(long)]
    connect: Option<String>,
    /// A per-frame signals file (`phasebench progress --out`, LeRobot's lerobot.frame_signals)
    /// whose episode_index is the dataset's episode id: its signals are plotted beside the
    /// cameras of the dataset episodes shown.
    #[arg(long)]
    signals: Option<PathBuf>,
    /// Replace --out if it exists.
    #[arg(long)]
    force: bool,
}

pub fn run(args: &VizArgs) -> Result<ExitCode> {
    let sink = match (&args.out, &args.connect) {
        (Some(path), _) => {
            if path.exists() && !args.force {
                anyhow::bail!(
                    "{}: already exists; pass --force to replace it",
                    path.display()
                );
            }
            Sink::File(path.clone())
        }
        (None, Some(url)) => Sink::Viewer(url.clone()),
        (None, None) => unreachable!("clap requires --out or --connect"),
    };
    let signals = args
        .signals
        .as_deref()
        .map(phasebench_dataset::lerobot::signals::FrameSignals::read)
        .transpose()?;
    let mut views = Vec::new();
    let mut rollouts = Vec::new();
    for source in &args.sources {
        if source.is_dir() {
            let ids = if args.episode.is_empty() {
                let ds = phasebench_dataset::Dataset::open(source)?;
                let first = *ds
                    .info()
                    .splits
                    .values()
                    .find_map(|s| s.episodes.first())
                    .with_context(|| {
                        format!("{}: the dataset has no episodes", source.display())
                    })?;
                vec![first]
            } else {
                args.episode.clone()
            };
            for id in ids {
                let mut view = EpisodeView::from_dataset(source, id)?;
                if let Some(file) = &signals {
                    let n = view.attach_signals(file, i64::try_from(id)?);
                    if n == 0 {
                        anyhow::bail!(
                            "{}: no signals for episode {id}",
                            args.signals.as_ref().expect("read").display()
                        );
                    }
                }
                views.push(view);
            }
        } else if phasebench_dataset::rollout_log::is_rollout_log(source)? {
            rollouts.push(RolloutView::from_mcap(source)?);
        } else {
            views.push(EpisodeView::from_mcap(source)?);
        }
    }
    let recorder = Recorder::new("phasebench", &sink)?;
    for view in &views {
        recorder.log_episode(view)?;
    }
    for rollout in &rollouts {
        recorder.log_rollout(rollout)?;
    }
    recorder.finish()?;
    let names: Vec<&str> = views
        .iter()
        .map(|v| v.name.as_str())
        .chain(rollouts.iter().map(|r| r.name.as_str()))
        .collect();
    match &sink {
        Sink::File(path) => println!(
            "wrote {} ({}): open it with `rerun {}`",
            path.display(),
            names.join(", "),
            path.display()
        ),
        Sink::Viewer(url) => println!("streamed {} to {url}", names.join(", ")),
    }
    Ok(ExitCode::SUCCESS)
}
