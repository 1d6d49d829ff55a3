//! Publishing and downloading manifest-described directories (datasets and training runs) to and
//! from object storage: `file://`, `http(s)://`, `s3://` and `memory://` (object_store is built
//! with its `http` and `aws` features only: `gs://` and `az://` URLs are refused as unsupported).
//!
//! This crate owns object storage and HTTP: object_store, an HTTP client and TLS live here, so
//! that the crates that only read and write data (`phasebench-dataset` and everything built on
//! it) never compile them (checked by `.ci/check-layering.sh`; `phasebench-viz`'s rerun brings
//! a gRPC stack of its own for streaming to a viewer). Only the CLI depends on it.
//!
//! Remote layout under the URL (one "repository"):
//!
//! ```text
//! URL/revisions/<revision>/<every file of the manifest>
//! URL/revisions/<revision>/manifest.json     uploaded last: a revision without it does not exist
//! URL/tags/<tag>.json                        {"revision": "..."}: a movable name ("latest")
//! ```
//!
//! A revision is immutable: publishing a different manifest under an existing revision is refused.
//! The default revision name is the first 16 hex digits of the manifest's SHA-256, so the same
//! bytes always publish to the same revision. Downloads are driven by the manifest: every file
//! is fetched to a `.partial` name, checked against its size and SHA-256 (re-fetched once on a
//! mismatch), then renamed into place; `manifest.json` is written last, so an interrupted
//! download never looks complete, and a rerun fetches only what is missing or wrong.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use futures::{StreamExt, TryStreamExt};
use object_store::path::Path as StorePath;
use object_store::{ObjectStore, ObjectStoreExt, PutMode, PutOptions, PutPayload};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use phasebench_dataset::layout::{self, MANIFEST_PATH};
use phasebench_dataset::manifest::{Manifest, ManifestEntry};
use phasebench_dataset::{DatasetError, fsutil};

/// Result alias for remote operations.
pub type Result<T, E = RemoteError> = std::result::Result<T, E>;

/// What can go wrong publishing or downloading. Every variant names the URL or file at fault.
#[derive(Debug, thiserror::Error)]
pub enum RemoteError {
    /// The URL does not parse or names an unsupported scheme.
    #[error("{url}: {message}")]
    BadUrl {
        /// The URL as given.
        url: String,
        /// What is wrong.
        message: String,
    },
    /// Nothing at this URL (HTTP 404, missing object or file).
    #[error("{url}: not found{hint}")]
    NotFound {
        /// The object's URL.
        url: String,
        /// What it means.
        hint: String,
    },
    /// A transfer failed (after retries).
    #[error("{url}: {message}")]
    Transfer {
        /// The object's URL.
        url: String,
        /// The underlying error.
        message: String,
    },
    /// A downloaded file does not match its manifest entry, even after fetching it again.
    #[error(
        "{url}: {message} (fetched twice); the published copy is corrupted: republish it or pick another revision"
    )]
    Corrupted {
        /// The object's URL.
        url: String,
        /// Size or checksum mismatch.
        message: String,
    },
    /// Publishing other bytes under an existing, immutable revision.
    #[error(
        "{url}: revision {revision:?} is already published with a different manifest; revisions are immutable: publish under another --revision (tags such as 'latest' can move)"
    )]
    RevisionExists {
        /// The repository URL.
        url: String,
        /// The revision.
        revision: String,
    },
    /// A revision or tag name that is not allowed.
    #[error(
        "invalid {what} {name:?}: use 1-64 ASCII letters, digits, '.', '_' or '-', not starting with '.'"
    )]
    BadName {
        /// "revision" or "tag".
        what: &'static str,
        /// The name.
        name: String,
    },
    /// The target directory holds something else; refusing to touch it.
    #[error("{}: {message}", path.display())]
    Target {
        /// The directory.
        path: PathBuf,
        /// What is there and what to do.
        message: String,
    },
    /// An error of the local dataset (I/O naming the file, a bad or unsafe manifest...).
    #[error(transparent)]
    Local(#[from] DatasetError),
}

/// Options of a transfer.
#[derive(Debug, Clone)]
pub struct TransferOptions {
    /// Files transferred at once.
    pub jobs: usize,
    /// Retries of a failed request or an interrupted transfer (with exponential backoff).
    pub retries: usize,
    /// First backoff; doubles on every retry.
    pub backoff: Duration,
}

impl Default for TransferOptions {
    fn default() -> Self {
        Self {
            jobs: 4,
            retries: 4,
            backoff: Duration::from_millis(200),
        }
    }
}

/// A progress event of a transfer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Progress {
    /// The transfer plan: files and bytes to move (files already verified are not counted).
    Start {
        /// Files to transfer.
        files: usize,
        /// Their total size.
        bytes: u64,
        /// Files already in place and verified (skipped).
        skipped: usize,
    },
    /// Bytes moved since the last event.
    Bytes(u64),
    /// One more file done.
    FileDone,
}

/// A parsed repository URL: an object store and the prefix inside it.
pub struct Remote {
    store: Arc<dyn ObjectStore>,
    prefix: StorePath,
    url: String,
}

impl std::fmt::Debug for Remote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Remote").field("url", &self.url).finish()
    }
}

/// Splits `URL@REVISION` (the part after the last `@`, when it contains no `/` or `:`) into the
/// URL and the revision or tag.
pub fn split_revision(spec: &str) -> (&str, Option<&str>) {
    match spec.rsplit_once('@') {
        Some((url, rev)) if !rev.is_empty() && !rev.contains(['/', ':']) && url.contains("://") => {
            (url, Some(rev))
        }
        _ => (spec, None),
    }
}

/// Whether `s` looks like a URL rather than a local path.
pub fn is_url(s: &str) -> bool {
    s.split_once("://").is_some_and(|(scheme, _)| {
        !scheme.is_empty()
            && scheme
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '+')
    })
}

fn check_name(what: &'static str, name: &str) -> Result<()> {
    let ok = !name.is_empty()
        && name.len() <= 64
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if ok {
        Ok(())
    } else {
        Err(RemoteError::BadName {
            what,
            name: name.to_string(),
        })
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("a tokio runtime")
}

impl Remote {
    /// Parses a repository URL. `http://` and `https://` use object_store's HTTP store (reads:
    /// GET/HEAD; publishing needs a server that accepts PUT, e.g. WebDAV); `s3://bucket/prefix`
    /// reads credentials and region from the usual `AWS_*` environment variables.
    pub fn parse(url: &str, options: &TransferOptions) -> Result<Self> {
        let bad = |message: String| RemoteError::BadUrl {
            url: url.to_string(),
            message,
        };
        let parsed = url::Url::parse(url).map_err(|e| bad(format!("not a URL: {e}")))?;
        let retry = object_store::RetryConfig {
            backoff: object_store::BackoffConfig {
                init_backoff: options.backoff,
                max_backoff: Duration::from_secs(10),
                base: 2.0,
            },
            max_retries: options.retries,
            retry_timeout: Duration::from_secs(120),
        };
        let client = object_store::ClientOptions::new()
            .with_allow_http(true)
            .with_connect_timeout(Duration::from_secs(10))
            .with_timeout(Duration::from_secs(300));
        // The object prefix of the HTTP and S3 stores: the URL's path.
        let url_prefix = || StorePath::from_url_path(parsed.path()).map_err(|e| bad(e.to_string()));
        let (store, prefix): (Arc<dyn ObjectStore>, StorePath) = match parsed.scheme() {
            "http" | "https" => {
                let base = &parsed[..url::Position::BeforePath];
                let store = object_store::http::HttpBuilder::new()
                    .with_url(base)
                    .with_client_options(client)
                    .with_retry(retry)
                    .build()
                    .map_err(|e| bad(e.to_string()))?;
                (Arc::new(store), url_prefix()?)
            }
            "s3" | "s3a" => {
                let store = object_store::aws::AmazonS3Builder::from_env()
                    .with_url(url)
                    .with_client_options(client)
                    .with_retry(retry)
                    .build()
                    .map_err(|e| bad(e.to_string()))?;
                (Arc::new(store), url_prefix()?)
            }
            "file" => {
                let dir = parsed
                    .to_file_path()
                    .map_err(|()| bad("a file:// URL needs an absolute path".into()))?;
                fsutil::create_dir_all(&dir)?;
                let store = object_store::local::LocalFileSystem::new_with_prefix(&dir)
                    .map_err(|e| bad(e.to_string()))?;
                (Arc::new(store), StorePath::default())
            }
            _ => {
                let (store, prefix) = object_store::parse_url_opts(&parsed, std::env::vars())
                    .map_err(|e| bad(format!("unsupported: {e}")))?;
                (Arc::from(store), prefix)
            }
        };
        Ok(Self {
            store,
            prefix,
            url: url.trim_end_matches('/').to_string(),
        })
    }

    fn path(&self, rel: &str) -> StorePath {
        rel.split('/')
            .fold(self.prefix.clone(), |p, part| p.clone().join(part))
    }

    fn url_of(&self, rel: &str) -> String {
        format!("{}/{rel}", self.url)
    }

    fn revision_file(revision: &str, rel: &str) -> String {
        format!("revisions/{revision}/{rel}")
    }

    fn tag_file(tag: &str) -> String {
        format!("tags/{tag}.json")
    }

    fn map_err(&self, rel: &str, e: object_store::Error) -> RemoteError {
        match e {
            object_store::Error::NotFound { .. } => RemoteError::NotFound {
                url: self.url_of(rel),
                hint: String::new(),
            },
            other => RemoteError::Transfer {
                url: self.url_of(rel),
                message: other.to_string(),
            },
        }
    }

    /// The object's bytes, or `None` when it does not exist.
    async fn get_optional(&self, rel: &str) -> Result<Option<Vec<u8>>> {
        match self.store.get(&self.path(rel)).await {
            Ok(r) => Ok(Some(
                r.bytes().await.map_err(|e| self.map_err(rel, e))?.to_vec(),
            )),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(self.map_err(rel, e)),
        }
    }

    async fn size_of(&self, rel: &str) -> Result<Option<u64>> {
        match self.store.head(&self.path(rel)).await {
            Ok(meta) => Ok(Some(meta.size)),
            Err(object_store::Error::NotFound { .. }) => Ok(None),
            Err(e) => Err(self.map_err(rel, e)),
        }
    }

    async fn put(&self, rel: &str, bytes: Vec<u8>, create: bool) -> Result<()> {
        let opts = PutOptions {
            mode: if create {
                PutMode::Create
            } else {
                PutMode::Overwrite
            },
            ..Default::default()
        };
        let retry_copy = create.then(|| bytes.clone());
        match self
            .store
            .put_opts(&self.path(rel), PutPayload::from(bytes), opts)
            .await
        {
            Ok(_) => Ok(()),
            // Stores without conditional writes (HTTP): the caller checked existence first.
            Err(object_store::Error::NotImplemented { .. }) if create => self
                .store
                .put(
                    &self.path(rel),
                    PutPayload::from(retry_copy.unwrap_or_default()),
                )
                .await
                .map(|_| ())
                .map_err(|e| self.map_err(rel, e)),
            Err(e) => Err(self.map_err(rel, e)),
        }
    }

    /// Resolves a revision or tag name (default `latest`) to a revision.
    async fn resolve(&self, name: Option<&str>) -> Result<String> {
        let name = name.unwrap_or(DEFAULT_TAG);
        check_name("revision or tag", name)?;
        if let Some(bytes) = self.get_optional(&Self::tag_file(name)).await? {
            let tag: Tag = serde_json::from_slice(&bytes).map_err(|e| RemoteError::Transfer {
                url: self.url_of(&Self::tag_file(name)),
                message: format!("invalid tag file: {e}"),
            })?;
            check_name("revision", &tag.revision)?;
            return Ok(tag.revision);
        }
        Ok(name.to_string())
    }
}

/// The tag a publish moves and a download without `@REVISION` reads.
pub const DEFAULT_TAG: &str = "latest";

#[derive(Debug, Serialize, Deserialize)]
struct Tag {
    revision: String,
}

/// What a publish did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Published {
    /// The revision the files are under.
    pub revision: String,
    /// Files uploaded (the others were already there).
    pub uploaded: usize,
    /// Files in the revision.
    pub files: usize,
    /// Tag moved to the revision, if any.
    pub tag: Option<String>,
}

/// Publishes the manifest-described directory `dir` (a dataset, or a training run with a
/// manifest) to the repository at `url`, under `revision` (default: derived from the manifest's
/// hash) and moves `tag` (e.g. `latest`) to it. Every local file is verified against the
/// manifest first; the manifest is uploaded last.
pub fn publish(
    dir: &Path,
    url: &str,
    revision: Option<&str>,
    tag: Option<&str>,
    options: &TransferOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Published> {
    let manifest = Manifest::read(dir)?;
    let manifest_path = Manifest::path_in(dir);
    let manifest_bytes =
        std::fs::read(&manifest_path).map_err(|e| DatasetError::io(&manifest_path, e))?;
    let revision = match revision {
        Some(r) => r.to_string(),
        None => hex::encode(Sha256::digest(&manifest_bytes))[..16].to_string(),
    };
    check_name("revision", &revision)?;
    if let Some(tag) = tag {
        check_name("tag", tag)?;
    }
    for entry in &manifest.files {
        if let Some(m) = Manifest::verify_entry(dir, entry)? {
            return Err(RemoteError::Target {
                path: dir.join(&entry.path),
                message: format!("{m}; refusing to publish it (run `phasebench dataset validate`)"),
            });
        }
    }
    let remote = Remote::parse(url, options)?;
    runtime().block_on(async {
        let manifest_rel = Remote::revision_file(&revision, MANIFEST_PATH);
        let complete = match remote.get_optional(&manifest_rel).await? {
            Some(existing) if existing != manifest_bytes => {
                return Err(RemoteError::RevisionExists {
                    url: remote.url.clone(),
                    revision: revision.clone(),
                });
            }
            Some(_) => true,
            None => false,
        };
        // Upload what is missing (a same-size object from an interrupted publish of these
        // bytes is kept: object stores write whole objects or nothing).
        let mut todo = Vec::new();
        for entry in &manifest.files {
            let rel = Remote::revision_file(&revision, &entry.path);
            if remote.size_of(&rel).await? != Some(entry.bytes) {
                todo.push(entry.clone());
            }
        }
        progress(Progress::Start {
            files: todo.len(),
            bytes: todo.iter().map(|e| e.bytes).sum(),
            skipped: manifest.files.len() - todo.len(),
        });
        let uploaded = todo.len();
        futures::stream::iter(todo.into_iter().map(|entry| {
            let remote = &remote;
            let revision = &revision;
            async move {
                let path = dir.join(&entry.path);
                let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
                let n = bytes.len() as u64;
                remote
                    .put(&Remote::revision_file(revision, &entry.path), bytes, false)
                    .await?;
                progress(Progress::Bytes(n));
                progress(Progress::FileDone);
                Ok::<_, RemoteError>(())
            }
        }))
        .buffer_unordered(options.jobs.max(1))
        .try_collect::<Vec<()>>()
        .await?;
        if !complete {
            match remote
                .put(&manifest_rel, manifest_bytes.clone(), true)
                .await
            {
                Ok(()) => {}
                // Someone published this revision meanwhile: fine only if it is the same.
                Err(e) => {
                    if remote.get_optional(&manifest_rel).await? != Some(manifest_bytes.clone()) {
                        return Err(e);
                    }
                }
            }
        }
        if let Some(tag) = tag {
            let body = serde_json::to_vec_pretty(&Tag {
                revision: revision.clone(),
            })
            .expect("a tag serializes");
            remote.put(&Remote::tag_file(tag), body, false).await?;
        }
        Ok(Published {
            revision: revision.clone(),
            uploaded,
            files: manifest.files.len(),
            tag: tag.map(str::to_string),
        })
    })
}

/// What a download did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Downloaded {
    /// The revision fetched.
    pub revision: String,
    /// Files fetched.
    pub fetched: usize,
    /// Files that were already in place and verified.
    pub skipped: usize,
    /// Bytes fetched.
    pub bytes: u64,
}

/// Marker of a download in progress: lets a rerun resume, and only for the same revision.
const MARKER: &str = ".phasebench-download.json";

#[derive(Debug, PartialEq, Serialize, Deserialize)]
struct Marker {
    url: String,
    revision: String,
    manifest_sha256: String,
}

/// Downloads `spec` (`URL[@REVISION-OR-TAG]`, default tag `latest`) into `dir`. Resumes an
/// interrupted download of the same revision; refuses a non-empty directory that is something
/// else unless `force` (which never deletes anything but the files the manifest names).
pub fn download(
    spec: &str,
    dir: &Path,
    force: bool,
    options: &TransferOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Downloaded> {
    let (url, name) = split_revision(spec);
    let remote = Remote::parse(url, options)?;
    let rt = runtime();
    let revision = rt.block_on(remote.resolve(name))?;
    download_revision(&remote, &rt, name, revision, dir, force, options, progress)
}

/// Downloads the already resolved `revision` of `remote` (`name`: what the user asked for, for
/// messages) into `dir`.
#[expect(
    clippy::too_many_arguments,
    reason = "one private step of `download` and `resolve`"
)]
fn download_revision(
    remote: &Remote,
    rt: &tokio::runtime::Runtime,
    name: Option<&str>,
    revision: String,
    dir: &Path,
    force: bool,
    options: &TransferOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Downloaded> {
    let url = remote.url.as_str();
    let manifest_rel = Remote::revision_file(&revision, MANIFEST_PATH);
    let manifest_bytes = rt
        .block_on(remote.get_optional(&manifest_rel))?
        .ok_or_else(|| RemoteError::NotFound {
            url: remote.url_of(&manifest_rel),
            hint: format!(
                " (no revision or tag {:?} is published at {url})",
                name.unwrap_or(DEFAULT_TAG)
            ),
        })?;
    let manifest_url = PathBuf::from(remote.url_of(&manifest_rel));
    let manifest: Manifest = serde_json::from_slice(&manifest_bytes)
        .map_err(|e| DatasetError::json(&manifest_url, e))?;
    phasebench_dataset::info::check_format_version(&manifest_url, &manifest.format_version)?;
    for entry in &manifest.files {
        layout::check_relative_path(&manifest_url, &entry.path)?;
    }
    let marker = Marker {
        url: url.to_string(),
        revision: revision.clone(),
        manifest_sha256: hex::encode(Sha256::digest(&manifest_bytes)),
    };
    prepare_target(dir, &manifest_bytes, &marker, force)?;
    fsutil::write_json_atomic(&dir.join(MARKER), &marker)?;

    // Verify what is already there; fetch the rest.
    let mut todo = Vec::new();
    let mut skipped = 0usize;
    for entry in &manifest.files {
        if Manifest::verify_entry(dir, entry)?.is_none() {
            skipped += 1;
        } else {
            todo.push(entry.clone());
        }
    }
    let bytes: u64 = todo.iter().map(|e| e.bytes).sum();
    progress(Progress::Start {
        files: todo.len(),
        bytes,
        skipped,
    });
    let fetched = todo.len();
    rt.block_on(
        futures::stream::iter(todo.into_iter().map(|entry| {
            let revision = &revision;
            async move { fetch_verified(remote, revision, &entry, dir, options, progress).await }
        }))
        .buffer_unordered(options.jobs.max(1))
        .try_collect::<Vec<()>>(),
    )?;
    // The manifest last: now the directory is complete.
    fsutil::write_atomic(&Manifest::path_in(dir), &manifest_bytes)?;
    let marker_path = dir.join(MARKER);
    std::fs::remove_file(&marker_path).map_err(|e| DatasetError::io(&marker_path, e))?;
    Ok(Downloaded {
        revision,
        fetched,
        skipped,
        bytes,
    })
}

fn prepare_target(dir: &Path, manifest_bytes: &[u8], marker: &Marker, force: bool) -> Result<()> {
    let target = |message: String| RemoteError::Target {
        path: dir.to_path_buf(),
        message,
    };
    if dir.exists() && !dir.is_dir() {
        return Err(target("exists and is not a directory".into()));
    }
    fsutil::create_dir_all(dir)?;
    let manifest_path = Manifest::path_in(dir);
    if manifest_path.exists() {
        let local =
            std::fs::read(&manifest_path).map_err(|e| DatasetError::io(&manifest_path, e))?;
        if local == manifest_bytes {
            // The same revision: re-verify and repair in place.
            std::fs::remove_file(&manifest_path)
                .map_err(|e| DatasetError::io(&manifest_path, e))?;
            return Ok(());
        }
        if !force {
            return Err(target(
                "holds another dataset (its manifest differs); pass --force to replace its files, or pick another directory".into(),
            ));
        }
        std::fs::remove_file(&manifest_path).map_err(|e| DatasetError::io(&manifest_path, e))?;
        return Ok(());
    }
    let marker_path = dir.join(MARKER);
    if marker_path.exists() {
        let text = std::fs::read(&marker_path).map_err(|e| DatasetError::io(&marker_path, e))?;
        let found: Option<Marker> = serde_json::from_slice(&text).ok();
        if found.as_ref() == Some(marker) || force {
            return Ok(());
        }
        return Err(target(format!(
            "holds an interrupted download of another revision ({}); pass --force to replace it",
            found.map_or_else(
                || "unreadable marker".into(),
                |m| format!("{}@{}", m.url, m.revision)
            )
        )));
    }
    let empty = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::io(dir, e))?
        .next()
        .is_none();
    if !empty && !force {
        return Err(target(
            "exists and is not empty; pass --force to download into it anyway".into(),
        ));
    }
    Ok(())
}

/// Fetches one file to its `.partial` name while hashing it, checks size and SHA-256, retries an
/// interrupted transfer with backoff and a mismatch once, then renames it into place.
async fn fetch_verified(
    remote: &Remote,
    revision: &str,
    entry: &ManifestEntry,
    dir: &Path,
    options: &TransferOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<()> {
    let rel = Remote::revision_file(revision, &entry.path);
    let dest = dir.join(&entry.path);
    if let Some(parent) = dest.parent() {
        fsutil::create_dir_all(parent)?;
    }
    let partial = fsutil::partial_path(&dest);
    let mut mismatches = 0usize;
    let mut failures = 0usize;
    loop {
        match fetch_once(remote, &rel, &partial, progress).await {
            Ok((size, sha)) => {
                let problem = if size != entry.bytes {
                    Some(format!("{size} bytes, the manifest says {}", entry.bytes))
                } else if sha != entry.sha256 {
                    Some("sha256 checksum mismatch".to_string())
                } else {
                    None
                };
                match problem {
                    None => {
                        fsutil::rename(&partial, &dest)?;
                        progress(Progress::FileDone);
                        return Ok(());
                    }
                    Some(message) => {
                        let _ = std::fs::remove_file(&partial);
                        mismatches += 1;
                        if mismatches >= 2 {
                            return Err(RemoteError::Corrupted {
                                url: remote.url_of(&rel),
                                message,
                            });
                        }
                    }
                }
            }
            Err(e @ (RemoteError::NotFound { .. } | RemoteError::Local(_))) => {
                let _ = std::fs::remove_file(&partial);
                return Err(e);
            }
            Err(e) => {
                let _ = std::fs::remove_file(&partial);
                failures += 1;
                if failures > options.retries {
                    return Err(e);
                }
                tokio::time::sleep(options.backoff * (1u32 << (failures - 1).min(6))).await;
            }
        }
    }
}

async fn fetch_once(
    remote: &Remote,
    rel: &str,
    partial: &Path,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<(u64, String)> {
    use std::io::Write;
    let result = remote
        .store
        .get(&remote.path(rel))
        .await
        .map_err(|e| remote.map_err(rel, e))?;
    let file = std::fs::File::create(partial).map_err(|e| DatasetError::io(partial, e))?;
    let mut out = std::io::BufWriter::new(file);
    let mut hasher = Sha256::new();
    let mut size = 0u64;
    let mut stream = result.into_stream();
    while let Some(chunk) = stream.next().await {
        let chunk = chunk.map_err(|e| remote.map_err(rel, e))?;
        hasher.update(&chunk);
        out.write_all(&chunk)
            .map_err(|e| DatasetError::io(partial, e))?;
        size += chunk.len() as u64;
        progress(Progress::Bytes(chunk.len() as u64));
    }
    let file = out
        .into_inner()
        .map_err(|e| DatasetError::io(partial, e.into_error()))?;
    file.sync_all().map_err(|e| DatasetError::io(partial, e))?;
    Ok((size, hex::encode(hasher.finalize())))
}

/// Resolves a dataset (or run) argument: a local path is returned as is; a `URL[@REVISION]` is
/// downloaded (verified) into the cache unless already there, and its cache directory returned.
pub fn resolve(
    spec: &str,
    options: &TransferOptions,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<PathBuf> {
    if !is_url(spec) {
        return Ok(PathBuf::from(spec));
    }
    let (url, name) = split_revision(spec);
    let remote = Remote::parse(url, options)?;
    let rt = runtime();
    let revision = rt.block_on(remote.resolve(name))?;
    let key = hex::encode(Sha256::digest(url.trim_end_matches('/').as_bytes()));
    let dir = fsutil::cache_root().join(&key[..16]).join(&revision);
    if Manifest::path_in(&dir).exists() {
        // Verified when it was downloaded; a cheap size check catches truncation since.
        let manifest = Manifest::read(&dir)?;
        let intact = manifest
            .files
            .iter()
            .all(|e| std::fs::metadata(dir.join(&e.path)).is_ok_and(|m| m.len() == e.bytes));
        if intact {
            return Ok(dir);
        }
    }
    download_revision(&remote, &rt, name, revision, &dir, true, options, progress)?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn revision_specs() {
        assert_eq!(
            split_revision("http://h:8080/ds@v1"),
            ("http://h:8080/ds", Some("v1"))
        );
        assert_eq!(
            split_revision("http://h:8080/ds"),
            ("http://h:8080/ds", None)
        );
        assert_eq!(
            split_revision("http://user@host/ds"),
            ("http://user@host/ds", None)
        );
        assert_eq!(
            split_revision("s3://b/p@latest"),
            ("s3://b/p", Some("latest"))
        );
        assert!(is_url("s3://bucket/x") && is_url("file:///tmp/x"));
        assert!(!is_url("/tmp/x") && !is_url("out/counting"));
        assert!(check_name("tag", "latest").is_ok());
        assert!(check_name("revision", "../x").is_err());
        assert!(check_name("revision", ".hidden").is_err());
        assert!(check_name("revision", "").is_err());
    }
}
