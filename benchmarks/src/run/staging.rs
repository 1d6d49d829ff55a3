//! The staging file of a run in progress, `OUT/results.partial.jsonl` (or
//! `results-shard-K-of-N.partial.jsonl`): what lets `phasebench eval run --resume` continue an
//! interrupted run where it stopped instead of at trial 0.
//!
//! Format (version [`STAGING_VERSION`]), one JSON value per line:
//! 1. a [`Header`]: the run's identity (suite and its hash, selection, embedder with its
//!    checkpoint and weights digests, renderer settings, provenance);
//! 2. one [`TrialRecord`] per finished trial, in the order trials finished, each line written
//!    whole and synced before the next trial can end.
//!
//! A run killed mid-line leaves a last line without its newline: it is dropped on resume (the
//! trial runs again) and the file cut back to its last whole line. Any other line that does not
//! parse, a header of another run, or a trial outside the selection is an error naming the file
//! and line; nothing is discarded silently. Trials are independent of what runs beside them
//! (see `phasebench_eval::harness`), so a resumed run's records equal an uninterrupted run's.
//! The result file is written from the staged and the new records together, and the staging
//! file removed after it, so a complete result file never coexists with a stale staging file
//! for long, and a half-finished run never looks complete.

use std::collections::BTreeMap;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use phasebench_eval::embedder::EmbedderInfo;
use phasebench_eval::harness::TrialRecord;
use serde::{Deserialize, Serialize};

use crate::results::Provenance;
use crate::suite::{Selection, Suite};

/// `format` of a staging header.
pub const STAGING_FORMAT: &str = "phasebench.run-staging";
/// Version of the staging layout.
pub const STAGING_VERSION: u32 = 1;

/// Errors of the staging file, naming it.
#[derive(Debug, thiserror::Error)]
pub enum StagingError {
    /// Reading or writing it failed.
    #[error("{}: {message}", path.display())]
    Io {
        /// The staging file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// A whole line does not parse.
    #[error("{}: line {line}: {message}", path.display())]
    Line {
        /// The staging file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// It was written by another run than the one asked to resume it.
    #[error(
        "{}: started by another run ({field}: it has {staged}, this run {now}); run it again as it was started, or pass --force to start over",
        path.display()
    )]
    Mismatch {
        /// The staging file.
        path: PathBuf,
        /// What differs.
        field: &'static str,
        /// The staging file's value.
        staged: String,
        /// This run's.
        now: String,
    },
}

/// The selection as the header records it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StagedSelection {
    /// Trials per goal (`None`: the full suite).
    pub tasks_per_goal: Option<u32>,
    /// This shard.
    pub shard_index: u32,
    /// Of this many.
    pub num_shards: u32,
}

impl From<Selection> for StagedSelection {
    fn from(s: Selection) -> Self {
        Self {
            tasks_per_goal: s.tasks_per_goal,
            shard_index: s.shard_index,
            num_shards: s.num_shards,
        }
    }
}

/// The first line: which run the trials belong to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// [`STAGING_FORMAT`].
    pub format: String,
    /// [`STAGING_VERSION`].
    pub version: u32,
    /// Suite id.
    pub suite_id: String,
    /// SHA-256 of the suite's spec.
    pub suite_sha256: String,
    /// What runs of it.
    pub selection: StagedSelection,
    /// The embedder (spec, name, checkpoint and weights digests).
    pub embedder: EmbedderInfo,
    /// Renderer multisampling.
    pub msaa: u32,
    /// Who started the run, when, on what (the result file keeps this date: the run's start).
    pub provenance: Provenance,
}

impl Header {
    /// The header of a run of `suite`.
    pub fn new(
        suite: &Suite,
        selection: Selection,
        embedder: &EmbedderInfo,
        msaa: u32,
        provenance: &Provenance,
    ) -> Self {
        Self {
            format: STAGING_FORMAT.to_string(),
            version: STAGING_VERSION,
            suite_id: suite.spec.id.clone(),
            suite_sha256: suite.sha256.clone(),
            selection: selection.into(),
            embedder: embedder.clone(),
            msaa,
            provenance: provenance.clone(),
        }
    }

    /// The first field in which `self` (staged) and `now` differ as runs, with both values
    /// (as JSON); the start date may differ (it is the staged run's).
    fn mismatch(&self, now: &Self) -> Option<(&'static str, String, String)> {
        fn j<T: Serialize + ?Sized>(v: &T) -> String {
            serde_json::to_string(v).unwrap_or_default()
        }
        let (a, b) = (&self.provenance, &now.provenance);
        [
            ("suite", j(&self.suite_id), j(&now.suite_id)),
            ("suite sha256", j(&self.suite_sha256), j(&now.suite_sha256)),
            ("selection", j(&self.selection), j(&now.selection)),
            ("embedder", j(&self.embedder.name), j(&now.embedder.name)),
            (
                "checkpoint sha256",
                j(&self.embedder.checkpoint_sha256),
                j(&now.embedder.checkpoint_sha256),
            ),
            (
                "weights sha256",
                j(&self.embedder.weights_sha256),
                j(&now.embedder.weights_sha256),
            ),
            ("embedder", j(&self.embedder), j(&now.embedder)),
            ("msaa", j(&self.msaa), j(&now.msaa)),
            (
                "phasebench version",
                j(&a.phasebench_version),
                j(&b.phasebench_version),
            ),
            ("git commit", j(&a.git_commit), j(&b.git_commit)),
            ("hardware", j(&a.hardware), j(&b.hardware)),
        ]
        .into_iter()
        .find(|(_, staged, now)| staged != now)
    }
}

/// The staging file of the result file `results`: `results.partial.jsonl` beside
/// `results.parquet`.
pub fn path_for(results: &Path) -> PathBuf {
    let stem = results
        .file_stem()
        .map_or_else(|| "results".into(), |s| s.to_string_lossy().into_owned());
    results.with_file_name(format!("{stem}.partial.jsonl"))
}

/// What a staging file holds.
#[derive(Debug)]
pub struct Staged {
    /// Its header.
    pub header: Header,
    /// Finished trials by suite index.
    pub records: BTreeMap<u64, TrialRecord>,
    /// Bytes of whole lines (a half-written last line starts here).
    whole_len: u64,
    /// Whether a half-written last line was dropped.
    pub dropped_partial_line: bool,
}

/// Reads the staging file at `path`.
pub fn read(path: &Path) -> Result<Staged, StagingError> {
    let io = |e: std::io::Error| StagingError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let whole_len = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let dropped_partial_line = whole_len < bytes.len();
    let text = std::str::from_utf8(&bytes[..whole_len]).map_err(|e| StagingError::Io {
        path: path.to_path_buf(),
        message: format!("not UTF-8: {e}"),
    })?;
    let line_err = |line: usize, message: String| StagingError::Line {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut lines = text.lines().enumerate();
    let header: Header = match lines.next() {
        Some((_, l)) => serde_json::from_str(l)
            .map_err(|e| line_err(1, format!("not a staging header: {e}")))?,
        None => {
            return Err(StagingError::Io {
                path: path.to_path_buf(),
                message: "empty (no header line): remove it or pass --force".into(),
            });
        }
    };
    if header.format != STAGING_FORMAT || header.version != STAGING_VERSION {
        return Err(line_err(
            1,
            format!(
                "format {} version {}; this build reads {STAGING_FORMAT} version {STAGING_VERSION}",
                header.format, header.version
            ),
        ));
    }
    let mut records = BTreeMap::new();
    for (i, line) in lines {
        let record: TrialRecord = serde_json::from_str(line)
            .map_err(|e| line_err(i + 1, format!("not a trial record: {e}")))?;
        let trial = record.spec.index;
        if records.insert(trial, record).is_some() {
            return Err(line_err(i + 1, format!("trial {trial} appears twice")));
        }
    }
    Ok(Staged {
        header,
        records,
        whole_len: whole_len as u64,
        dropped_partial_line,
    })
}

/// Checks that `staged` belongs to the run `now` and holds only trials of `selection`
/// (suite indices).
pub fn check(
    path: &Path,
    staged: &Staged,
    now: &Header,
    selection: &[u64],
) -> Result<(), StagingError> {
    if let Some((field, staged, now)) = staged.header.mismatch(now) {
        return Err(StagingError::Mismatch {
            path: path.to_path_buf(),
            field,
            staged,
            now,
        });
    }
    let wanted: std::collections::BTreeSet<u64> = selection.iter().copied().collect();
    if let Some(extra) = staged.records.keys().find(|t| !wanted.contains(t)) {
        return Err(StagingError::Io {
            path: path.to_path_buf(),
            message: format!("holds trial {extra}, which is not in this run's selection"),
        });
    }
    Ok(())
}

/// A run's staging file, ready for its next trials.
pub struct Opened {
    /// Where finished trials go.
    pub writer: Writer,
    /// Trials an interrupted run finished (empty for a new run).
    pub records: BTreeMap<u64, TrialRecord>,
    /// The run's header: the staged one when resuming (its provenance keeps the run's start).
    pub header: Header,
    /// What to tell the user: a half-written last line was dropped.
    pub warning: Option<String>,
}

/// Opens the staging file at `path` for the run `header` of the trials `selection` (suite
/// indices): continues the one there when `resume` (checked with [`check`]), or starts a new one.
pub fn open(
    path: &Path,
    resume: bool,
    header: Header,
    selection: &[u64],
) -> Result<Opened, StagingError> {
    if resume && path.exists() {
        let staged = read(path)?;
        check(path, &staged, &header, selection)?;
        let writer = Writer::append(path, &staged)?;
        return Ok(Opened {
            writer,
            warning: staged.dropped_partial_line.then(|| {
                format!(
                    "{}: dropped a half-written last line (that trial runs again)",
                    path.display()
                )
            }),
            records: staged.records,
            header: staged.header,
        });
    }
    Ok(Opened {
        writer: Writer::create(path, &header)?,
        records: BTreeMap::new(),
        header,
        warning: None,
    })
}

/// Removes the staging file of a finished run; what to tell the user if it cannot.
pub fn remove(path: &Path) -> Option<String> {
    std::fs::remove_file(path).err().map(|e| {
        format!(
            "{}: cannot remove the finished run's staging file: {e}",
            path.display()
        )
    })
}

/// An open staging file that finished trials are appended to.
pub struct Writer {
    path: PathBuf,
    file: File,
}

impl Writer {
    /// Starts a new staging file at `path` with `header` (replacing any).
    pub fn create(path: &Path, header: &Header) -> Result<Self, StagingError> {
        let mut file = File::create(path).map_err(|e| StagingError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let mut line = serde_json::to_vec(header).expect("headers serialize");
        line.push(b'\n');
        let mut w = Self {
            path: path.to_path_buf(),
            file: {
                file.write_all(&line)
                    .and_then(|()| file.sync_data())
                    .map_err(|e| StagingError::Io {
                        path: path.to_path_buf(),
                        message: e.to_string(),
                    })?;
                file
            },
        };
        w.sync_dir();
        Ok(w)
    }

    /// Reopens the staging file `staged` was read from, cut back to its whole lines.
    pub fn append(path: &Path, staged: &Staged) -> Result<Self, StagingError> {
        let io = |e: std::io::Error| StagingError::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        };
        let file = OpenOptions::new().write(true).open(path).map_err(io)?;
        file.set_len(staged.whole_len).map_err(io)?;
        let mut file = OpenOptions::new().append(true).open(path).map_err(io)?;
        file.flush().map_err(io)?;
        Ok(Self {
            path: path.to_path_buf(),
            file,
        })
    }

    /// Appends one finished trial, synced.
    pub fn push(&mut self, record: &TrialRecord) -> Result<(), StagingError> {
        let mut line = serde_json::to_vec(record).expect("trial records serialize");
        line.push(b'\n');
        self.file
            .write_all(&line)
            .and_then(|()| self.file.sync_data())
            .map_err(|e| StagingError::Io {
                path: self.path.clone(),
                message: e.to_string(),
            })
    }

    /// Makes the file's creation durable (best effort: not every filesystem syncs directories).
    fn sync_dir(&mut self) {
        if let Some(dir) = self.path.parent()
            && let Ok(d) = File::open(dir)
        {
            let _ = d.sync_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use phasebench_eval::harness::{StageTimes, StepRecord, StopReason, TrialSpec};

    fn record(index: u64) -> TrialRecord {
        TrialRecord {
            spec: TrialSpec {
                index,
                seed: 1000 + index,
                goal_phase: 3,
                goal_count: 3,
                initial_count: 5,
                reference: 0,
                preset: phasebench_datagen::appearance::Preset::Train,
                roll: None,
            },
            initial_count: 5,
            final_count: 4,
            steps: vec![StepRecord {
                count: 5,
                nearest: 1,
                // Values whose shortest decimal is long: they must come back bit for bit.
                distance_to_goal: 0.1f32 + f32::EPSILON * f32::from(u8::try_from(index).unwrap()),
                action: "remove".into(),
                robot: [1.0 / 3.0, -2.0e-7],
            }],
            path_length_m: std::f32::consts::PI,
            planner_retries: 0,
            stop: StopReason::Cap,
            failure: None,
            roll: None,
            times: StageTimes {
                setup_s: 0.1 + 0.2,
                ..StageTimes::default()
            },
        }
    }

    fn header(name: &str) -> Header {
        let suite = Suite::load("counting-v2").unwrap();
        let info = EmbedderInfo {
            spec: phasebench_eval::embedder::EmbedderSpec::Oracle,
            name: name.into(),
            dim: 1,
            checkpoint_sha256: None,
            weights_sha256: None,
            trained_with_labels: false,
        };
        Header::new(
            &suite,
            Selection::default(),
            &info,
            4,
            &Provenance::here("abc", "test adapter"),
        )
    }

    #[test]
    fn trials_come_back_exactly_and_a_half_written_line_is_dropped_and_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = path_for(&dir.path().join("results-shard-1-of-4.parquet"));
        assert!(path.ends_with("results-shard-1-of-4.partial.jsonl"));
        let h = header("oracle");
        let mut w = Writer::create(&path, &h).unwrap();
        for i in [7, 3] {
            w.push(&record(i)).unwrap();
        }
        drop(w);
        let whole = std::fs::read(&path).unwrap();
        // Killed while writing a third trial.
        std::fs::write(&path, [&whole[..], b"{\"spec\":{\"ind"].concat()).unwrap();
        let staged = read(&path).unwrap();
        assert!(staged.dropped_partial_line);
        assert_eq!(staged.header, h);
        assert_eq!(staged.records.len(), 2);
        assert_eq!(staged.records[&7], record(7));
        assert_eq!(staged.records[&3], record(3));
        check(&path, &staged, &h, &[3, 5, 7]).unwrap();
        let mut w = Writer::append(&path, &staged).unwrap();
        w.push(&record(5)).unwrap();
        drop(w);
        let again = read(&path).unwrap();
        assert!(!again.dropped_partial_line);
        assert_eq!(again.records.keys().copied().collect::<Vec<_>>(), [3, 5, 7]);
        assert_eq!(again.records[&5], record(5));
    }

    #[test]
    fn another_run_a_foreign_trial_or_a_bad_line_is_an_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("results.partial.jsonl");
        let mut w = Writer::create(&path, &header("oracle")).unwrap();
        w.push(&record(7)).unwrap();
        drop(w);
        let staged = read(&path).unwrap();
        let e = check(&path, &staged, &header("pixels"), &[7])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("results.partial.jsonl") && e.contains("embedder") && e.contains("--force"),
            "{e}"
        );
        let e = check(&path, &staged, &header("oracle"), &[1, 2])
            .unwrap_err()
            .to_string();
        assert!(e.contains("trial 7"), "{e}");
        // A whole line that is not a trial (not the half-written last one).
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(b"{\"not\": \"a trial\"}\n");
        std::fs::write(&path, &bytes).unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(
            e.contains("line 3") && e.contains("not a trial record"),
            "{e}"
        );
        // The same trial twice.
        let mut w = Writer::create(&path, &header("oracle")).unwrap();
        w.push(&record(7)).unwrap();
        w.push(&record(7)).unwrap();
        drop(w);
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("trial 7 appears twice"), "{e}");
        // Not a staging file at all.
        std::fs::write(&path, b"PAR1\n").unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(e.contains("line 1") && e.contains("header"), "{e}");
    }
}
