//! `phasebench dataset publish | download`: manifest-driven transfers to and from object storage.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use phasebench_dataset::manifest::Manifest;
use phasebench_hub::{self as remote, Progress, TransferOptions};

#[derive(Debug, Args)]
pub struct PublishArgs {
    /// A dataset directory, or a training run directory (config.json, checkpoints/).
    dir: PathBuf,
    /// Repository URL: file:///abs/path, http(s)://host/path (a server that accepts PUT),
    /// s3://bucket/prefix (credentials from AWS_* variables), gs://, az://.
    url: String,
    /// Revision name (immutable once published). Default: derived from the manifest's hash.
    #[arg(long)]
    revision: Option<String>,
    /// Tag to move to this revision.
    #[arg(long, default_value = remote::DEFAULT_TAG)]
    tag: String,
    /// Do not move any tag.
    #[arg(long, conflicts_with = "tag")]
    no_tag: bool,
    /// Files uploaded at once.
    #[arg(long, default_value_t = TransferOptions::default().jobs)]
    jobs: usize,
}

#[derive(Debug, Args)]
pub struct DownloadArgs {
    /// URL, URL@REVISION or URL@TAG (default tag: latest).
    url: String,
    /// Target directory.
    dir: PathBuf,
    /// Download into a non-empty directory or over another dataset.
    #[arg(long)]
    force: bool,
    /// Files fetched at once.
    #[arg(long, default_value_t = TransferOptions::default().jobs)]
    jobs: usize,
    /// Retries of a failed transfer (exponential backoff).
    #[arg(long, default_value_t = TransferOptions::default().retries)]
    retries: usize,
}

/// A progress bar in bytes, with files in the message; hidden off a terminal.
fn transfer_bar(verb: &'static str) -> (ProgressBar, impl Fn(Progress) + Sync) {
    let bar = ProgressBar::new(0);
    bar.set_style(
        ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:30} {bytes}/{total_bytes} ({binary_bytes_per_sec}, ETA {eta}) {msg}",
        )
        .expect("valid template"),
    );
    let b = bar.clone();
    let files = std::sync::atomic::AtomicUsize::new(0);
    let total = std::sync::atomic::AtomicUsize::new(0);
    let on_progress = move |p: Progress| match p {
        Progress::Start {
            files: n, bytes, ..
        } => {
            b.set_length(bytes);
            total.store(n, std::sync::atomic::Ordering::Relaxed);
            b.set_message(format!("{verb} 0/{n} files"));
        }
        Progress::Bytes(n) => b.inc(n),
        Progress::FileDone => {
            let done = files.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            let n = total.load(std::sync::atomic::Ordering::Relaxed);
            b.set_message(format!("{verb} {done}/{n} files"));
        }
    };
    (bar, on_progress)
}

/// A training run or a finished slice of an array job has no manifest of its own: build one
/// over its files before publishing.
fn ensure_manifest(dir: &Path) -> Result<()> {
    if Manifest::path_in(dir).exists() {
        return Ok(());
    }
    let kind = if phasebench_train::run_layout::is_run(dir) {
        Some("training run")
    } else if dir
        .join(phasebench_dataset::layout::SLICE_COMPLETE_PATH)
        .is_file()
    {
        Some("finished slice")
    } else {
        None
    };
    if let Some(kind) = kind {
        let manifest = Manifest::build(dir)?;
        manifest.write(dir)?;
        eprintln!(
            "{}: wrote manifest.json for this {kind} ({} files)",
            dir.display(),
            manifest.files.len()
        );
        return Ok(());
    }
    anyhow::bail!(
        "{}: no manifest.json: not a complete dataset (or training run); run `phasebench dataset validate` on it",
        dir.display()
    )
}

pub fn publish(args: &PublishArgs) -> Result<ExitCode> {
    ensure_manifest(&args.dir)?;
    let options = TransferOptions {
        jobs: args.jobs.max(1),
        ..TransferOptions::default()
    };
    let (bar, on_progress) = transfer_bar("uploaded");
    let tag = (!args.no_tag).then_some(args.tag.as_str());
    let published = remote::publish(
        &args.dir,
        &args.url,
        args.revision.as_deref(),
        tag,
        &options,
        &on_progress,
    );
    bar.finish_and_clear();
    let published = published.with_context(|| format!("publishing {}", args.dir.display()))?;
    println!(
        "published {} to {}@{} ({} of {} files uploaded{})",
        args.dir.display(),
        args.url,
        published.revision,
        published.uploaded,
        published.files,
        published
            .tag
            .map(|t| format!("; tag {t} -> {}", published.revision))
            .unwrap_or_default()
    );
    Ok(ExitCode::SUCCESS)
}

pub fn download(args: &DownloadArgs) -> Result<ExitCode> {
    let options = TransferOptions {
        jobs: args.jobs.max(1),
        retries: args.retries,
        ..TransferOptions::default()
    };
    let (bar, on_progress) = transfer_bar("fetched");
    let done = remote::download(&args.url, &args.dir, args.force, &options, &on_progress);
    bar.finish_and_clear();
    let done = done.with_context(|| format!("downloading {}", args.url))?;
    println!(
        "downloaded {} (revision {}) to {}: {} files fetched ({} bytes), {} already verified",
        args.url,
        done.revision,
        args.dir.display(),
        done.fetched,
        done.bytes,
        done.skipped
    );
    Ok(ExitCode::SUCCESS)
}

/// A `--data` argument: a local directory, or a URL downloaded (verified) into the cache.
pub fn resolve_data(spec: &str) -> Result<PathBuf> {
    if !remote::is_url(spec) {
        return Ok(PathBuf::from(spec));
    }
    let (bar, on_progress) = transfer_bar("fetched");
    let dir = remote::resolve(spec, &TransferOptions::default(), &on_progress);
    bar.finish_and_clear();
    let dir = dir.with_context(|| format!("fetching {spec}"))?;
    eprintln!("{spec}: using the verified copy in {}", dir.display());
    Ok(dir)
}
