//! `phasebench progress`: per-frame progress of an embedder on a dataset, written as LeRobot's
//! `lerobot.frame_signals` v1 (`phasebench_dataset::lerobot::signals`).

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use phasebench_dataset::DecodedSplit;
use phasebench_dataset::lerobot::signals::FrameSignals;
use phasebench_eval::progress::{Goal, ProgressKind, descriptors, signals};
use serde::Serialize;

#[derive(Debug, Args)]
pub struct ProgressArgs {
    /// Embedder: tcn:RUN (a run directory, or a published run URL or URL@REVISION;
    /// tcn:RUN@latest), pixels, random-init, external:CMD (as eval offline).
    #[arg(long)]
    embedder: String,
    /// The data (a phasebench dataset's robot view, or a LeRobot dataset's camera).
    #[command(flatten)]
    source: crate::eval_cmd::DataArgs,
    /// What phasebench.progress measures: toward-goal (the goal episodes' final frames; an
    /// episode that does not get there does not reach 1) or hindsight (each episode's own last
    /// frame; every episode ends at 1, written as phasebench.hindsight_progress).
    #[arg(long, value_enum, default_value_t = ProgressArg::TowardGoal)]
    progress: ProgressArg,
    /// toward-goal: the split of the same data whose episodes define the goal (their final
    /// frames).
    #[arg(long, default_value = "train")]
    goal_split: String,
    /// An episode of the same data as the reference sequence: adds
    /// phasebench.reference_phase, each frame's nearest reference frame over its length.
    #[arg(long)]
    reference_episode: Option<u64>,
    /// The signals file (Parquet).
    #[arg(long)]
    out: PathBuf,
    /// Replace --out if it exists.
    #[arg(long)]
    force: bool,
}

/// `--progress`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ProgressArg {
    /// Toward the goal episodes' final frames.
    TowardGoal,
    /// Toward each episode's own last frame.
    Hindsight,
}

impl From<ProgressArg> for ProgressKind {
    fn from(a: ProgressArg) -> Self {
        match a {
            ProgressArg::TowardGoal => Self::TowardGoal,
            ProgressArg::Hindsight => Self::Hindsight,
        }
    }
}

/// The frames to score: one camera, keys `(episode, view, frame)`, the frames' global index,
/// the view, a description of the data for the provenance.
struct Frames {
    frames: DecodedSplit,
    index: Vec<i64>,
    view: u16,
    provenance: DataProvenance,
}

/// The signals file's `provenance`: what made it, from which embedder and data.
#[derive(Debug, Serialize)]
struct Provenance<'a> {
    producer: String,
    git_commit: &'static str,
    embedder: &'a phasebench_eval::embedder::EmbedderInfo,
    data: &'a DataProvenance,
    progress: ProgressKind,
    /// toward-goal: the split whose episodes' final frames are the goal, and those episodes.
    #[serde(skip_serializing_if = "Option::is_none")]
    goal: Option<GoalProvenance<'a>>,
    reference_episode: Option<u64>,
}

/// Where the goal came from.
#[derive(Debug, Serialize)]
struct GoalProvenance<'a> {
    split: &'a str,
    episodes: Vec<u64>,
    scale: f64,
}

/// The scored data: its directory and content digest, its format, split and camera.
#[derive(Debug, Serialize)]
struct DataProvenance {
    dataset: String,
    dataset_sha256: String,
    /// `phasebench`, or `lerobot v3.0` (its codebase version).
    format: String,
    split: Option<String>,
    /// The phasebench view index scored (native data).
    #[serde(skip_serializing_if = "Option::is_none")]
    view: Option<u16>,
    /// The LeRobot camera key scored (imported data).
    #[serde(skip_serializing_if = "Option::is_none")]
    camera: Option<String>,
}

fn native(dir: &Path, split: &str) -> Result<Frames> {
    let ds = phasebench_dataset::Dataset::open(dir)?;
    let view = ds
        .info()
        .views
        .iter()
        .find(|v| v.is_robot_view)
        .map(|v| v.index)
        .with_context(|| format!("{}: no robot view", dir.display()))?;
    let frames = ds.load_split_where(split, |k| k.view == view)?;
    let index = (0..i64::try_from(frames.len())?).collect();
    let provenance = DataProvenance {
        dataset: dir.display().to_string(),
        dataset_sha256: ds.manifest().content_sha256(),
        format: "phasebench".to_string(),
        split: Some(split.to_string()),
        view: Some(view),
        camera: None,
    };
    Ok(Frames {
        frames,
        index,
        view,
        provenance,
    })
}

/// The frames of `split` (`None`: the data's default) of the data `src` names.
fn load(src: &crate::eval_cmd::DataArgs, split: Option<&str>) -> Result<Frames> {
    let src_split = crate::eval_cmd::DataArgs {
        split: split.map(str::to_string).or_else(|| src.split.clone()),
        ..src.clone()
    };
    Ok(if let Some(dir) = src.lerobot()? {
        let imported = src_split.load_lerobot(&dir)?;
        let provenance = DataProvenance {
            dataset: dir.display().to_string(),
            dataset_sha256: imported.dataset_sha256,
            format: format!("lerobot {}", imported.info.codebase_version),
            split: src_split.split.clone(),
            view: None,
            camera: Some(imported.cameras[0].clone()),
        };
        Frames {
            frames: imported.frames,
            index: imported.index,
            view: 0,
            provenance,
        }
    } else {
        native(
            &crate::remote_cmd::resolve_data(&src.data)?,
            src_split.split.as_deref().unwrap_or("test"),
        )?
    })
}

/// The goal of `--progress toward-goal`: the episodes of `split` of the same data, only
/// each one's first and last frames embedded; and those episodes.
fn goal_of(
    source: &crate::eval_cmd::DataArgs,
    split: &str,
    embedder: &dyn phasebench_eval::embedder::Embedder,
) -> Result<(Goal, Vec<u64>)> {
    let g = load(source, Some(split))?;
    let keys = &g.frames.keys;
    let seq = |j: usize| (keys[j].episode, keys[j].view);
    let ends: Vec<usize> = (0..keys.len())
        .filter(|&i| {
            keys[i].view == g.view
                && (i == 0 || seq(i - 1) != seq(i) || i + 1 == keys.len() || seq(i + 1) != seq(i))
        })
        .collect();
    let ends_split = g.frames.select(&ends);
    let gemb = phasebench_eval::offline::embed_split(embedder, &ends_split)?;
    // Consecutive rows of one episode: its first and last frame.
    let pairs: Vec<(&[f32], &[f32])> = (0..ends.len().saturating_sub(1))
        .filter(|&k| {
            let (a, b) = (ends_split.keys[k], ends_split.keys[k + 1]);
            a.episode == b.episode && a.phase < b.phase
        })
        .map(|k| (gemb.row(k), gemb.row(k + 1)))
        .collect();
    let goal =
        Goal::from_ends(&pairs).with_context(|| format!("--goal-split {split}: no episodes"))?;
    let mut episodes: Vec<u64> = ends_split.keys.iter().map(|k| k.episode).collect();
    episodes.dedup();
    Ok((goal, episodes))
}

pub fn run(args: &ProgressArgs) -> Result<ExitCode> {
    if args.out.exists() && !args.force {
        anyhow::bail!(
            "{}: already exists; pass --force to overwrite it",
            args.out.display()
        );
    }
    let kind = ProgressKind::from(args.progress);
    let source = match args.source.lerobot()? {
        Some(dir) => args.source.with_run_split_seed(&dir, &args.embedder),
        None => args.source.clone(),
    };
    let f = load(&source, None)?;
    // A published run (`tcn:URL[@REVISION]`) is fetched and verified as `eval` fetches it.
    let (embedder, info) =
        crate::eval_cmd::load_embedder(&args.embedder, [f.frames.height, f.frames.width])?;
    let emb = phasebench_eval::offline::embed_split(embedder.as_ref(), &f.frames)?;
    let seqs = emb.ordered_sequences()?;
    let reference = match args.reference_episode {
        None => None,
        Some(e) => Some(seqs.get(&(e, f.view)).with_context(|| {
            format!("--reference-episode {e}: no such episode in the frames scored")
        })?),
    };
    let goal = match kind {
        ProgressKind::Hindsight => None,
        ProgressKind::TowardGoal => Some(goal_of(&source, &args.goal_split, embedder.as_ref())?),
    };
    let per_sequence = signals(
        &emb,
        &seqs,
        f.view,
        goal.as_ref().map(|(g, _)| g),
        reference.map(Vec::as_slice),
    );
    let mut out = FrameSignals {
        index: Vec::new(),
        episode_index: Vec::new(),
        frame_index: Vec::new(),
        signals: descriptors(kind, reference.is_some())
            .into_iter()
            .map(|d| (d, Vec::new()))
            .collect(),
        provenance: serde_json::to_value(Provenance {
            producer: format!("phasebench {}", env!("CARGO_PKG_VERSION")),
            git_commit: env!("PHASEBENCH_GIT_COMMIT"),
            embedder: &info,
            data: &f.provenance,
            progress: kind,
            goal: goal.as_ref().map(|(g, episodes)| GoalProvenance {
                split: &args.goal_split,
                episodes: episodes.clone(),
                scale: g.scale,
            }),
            reference_episode: args.reference_episode,
        })?,
    };
    for s in &per_sequence {
        for (t, &row) in s.rows.iter().enumerate() {
            out.index.push(f.index[row]);
            out.episode_index.push(i64::try_from(s.episode)?);
            out.frame_index.push(i64::try_from(t)?);
            out.signals[0].1.push(s.progress[t]);
            out.signals[1].1.push(s.progress[t]);
            if let Some(r) = &s.reference_phase {
                out.signals[2].1.push(Some(r[t]));
            }
        }
    }
    out.write(&args.out, args.force)?;
    println!(
        "wrote {}: {} frames of {} episodes, signals {}",
        args.out.display(),
        out.index.len(),
        per_sequence.len(),
        out.signals
            .iter()
            .map(|(d, _)| d.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    );
    Ok(ExitCode::SUCCESS)
}
