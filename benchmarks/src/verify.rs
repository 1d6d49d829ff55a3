//! Checking a result file before it joins a leaderboard (`phasebench leaderboard verify`):
//! its schema and format, every row against its own per-step record
//! ([`crate::results::row_problems`]: an edited outcome contradicts the steps it kept), its suite (a built-in one, same version and spec SHA-256), that it
//! holds every trial of the selection it claims with the suite's seeds and protocol, and its
//! provenance. With an embedder at hand, [`rerun_sample`] re-runs a sample of its trials and
//! compares the outcomes (trials are deterministic given the seeds, so they must be equal).

use std::collections::BTreeMap;
use std::path::Path;

use arrow::array::{Array, AsArray, RecordBatch};
use arrow::datatypes::{UInt32Type, UInt64Type};

use phasebench_eval::embedder::EmbedderSpec;

use crate::results::{self, ResultsError, file_err};
use crate::suite::{Selection, Suite};

/// What a check found: `problems` empty means the file passed.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Report {
    /// Facts about the file, one per line (suite, embedder, trials).
    pub facts: Vec<String>,
    /// What is wrong, one per line.
    pub problems: Vec<String>,
}

impl Report {
    /// Whether nothing is wrong.
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }
}

fn strings(b: &RecordBatch, name: &str) -> Vec<Option<String>> {
    b.column_by_name(name).map_or_else(Vec::new, |c| {
        let a = c.as_string::<i32>();
        (0..a.len())
            .map(|i| a.is_valid(i).then(|| a.value(i).to_string()))
            .collect()
    })
}

fn u32s(b: &RecordBatch, name: &str) -> Vec<u32> {
    b.column_by_name(name).map_or_else(Vec::new, |c| {
        c.as_primitive::<UInt32Type>().values().to_vec()
    })
}

fn u64s(b: &RecordBatch, name: &str) -> Vec<u64> {
    b.column_by_name(name).map_or_else(Vec::new, |c| {
        c.as_primitive::<UInt64Type>().values().to_vec()
    })
}

/// The selection a file claims (from its first row), and the suite it names.
fn claimed(b: &RecordBatch) -> Option<(String, Selection, bool)> {
    let id = strings(b, "suite_id").first().cloned().flatten()?;
    let reduced = b
        .column_by_name("reduced")
        .map(|c| c.as_boolean().value(0))?;
    let tpg = *u32s(b, "tasks_per_goal").first()?;
    let selection = Selection {
        tasks_per_goal: reduced.then_some(tpg),
        shard_index: *u32s(b, "shard_index").first()?,
        num_shards: *u32s(b, "num_shards").first()?,
    };
    Some((id, selection, reduced))
}

/// Checks one result file (see the module docs). Errors only when it cannot be read at all.
#[expect(
    clippy::too_many_lines,
    reason = "one check after the other, in the order reported"
)]
pub fn check(path: &Path) -> Result<Report, ResultsError> {
    let batch = results::read(path)?;
    let mut r = Report::default();
    r.problems.extend(results::schema_problems(&batch));
    if batch.num_rows() == 0 {
        r.problems.push("no rows".into());
    }
    if !r.problems.is_empty() {
        return Ok(r);
    }
    r.problems.extend(
        results::row_problems(&batch)
            .iter()
            .map(ToString::to_string),
    );
    let Some((id, selection, reduced)) = claimed(&batch) else {
        r.problems
            .push("cannot read the suite and selection of the first row".into());
        return Ok(r);
    };
    // Every row must claim the same suite, selection and embedder.
    for (col, values) in [
        ("suite_id", strings(&batch, "suite_id")),
        ("suite_sha256", strings(&batch, "suite_sha256")),
        ("embedder", strings(&batch, "embedder")),
        ("checkpoint_sha256", strings(&batch, "checkpoint_sha256")),
        ("weights_sha256", strings(&batch, "weights_sha256")),
    ] {
        if values.iter().any(|v| v != &values[0]) {
            r.problems.push(format!(
                "column {col} differs between rows (one run per file)"
            ));
        }
    }
    for col in [
        "suite_version",
        "tasks_per_goal",
        "shard_index",
        "num_shards",
    ] {
        let v = u32s(&batch, col);
        if v.iter().any(|x| *x != v[0]) {
            r.problems.push(format!(
                "column {col} differs between rows (one run per file)"
            ));
        }
    }
    let sha = strings(&batch, "suite_sha256")[0]
        .clone()
        .unwrap_or_default();
    let version = u32s(&batch, "suite_version")[0];
    let embedder = strings(&batch, "embedder")[0].clone().unwrap_or_default();
    r.facts
        .push(format!("suite {id} version {version}, spec sha256 {sha}"));
    r.facts.push(format!(
        "embedder {} ({}), checkpoint {}",
        phasebench_dataset::text::printable(&embedder),
        strings(&batch, "embedder_kind")[0]
            .clone()
            .unwrap_or_default(),
        strings(&batch, "checkpoint_sha256")[0]
            .clone()
            .unwrap_or_else(|| "-".into())
    ));
    match Suite::shipped_as(&id, version, &sha) {
        Err(e) => r.problems.push(format!("suite {id}: {e}")),
        Ok((suite, differences)) => {
            r.problems
                .extend(differences.iter().map(|d| format!("suite {id}: {d}")));
            match suite.trials(selection) {
                Err(e) => r.problems.push(format!("selection: {e}")),
                Ok(trials) => check_trials(&batch, &suite, &trials, &mut r),
            }
            r.facts.push(format!(
                "{} trials{}{}",
                batch.num_rows(),
                if reduced {
                    format!(
                        ", reduced to {} per goal",
                        selection.tasks_per_goal.unwrap_or(0)
                    )
                } else {
                    String::new()
                },
                if selection.num_shards > 1 {
                    format!(
                        ", shard {} of {}",
                        selection.shard_index, selection.num_shards
                    )
                } else {
                    String::new()
                }
            ));
        }
    }
    // Provenance.
    for col in [
        "phasebench_version",
        "git_commit",
        "date",
        "hardware",
        "embedder",
    ] {
        let v = strings(&batch, col);
        if let Some(i) = v
            .iter()
            .position(|s| s.as_deref().is_none_or(str::is_empty))
        {
            r.problems
                .push(format!("provenance: {col} is empty (row {i})"));
        }
    }
    for (i, d) in strings(&batch, "date").iter().enumerate() {
        if let Some(d) = d
            && humantime::parse_rfc3339(d).is_err()
        {
            r.problems
                .push(format!("provenance: date {d:?} of row {i} is not RFC 3339"));
            break;
        }
    }
    let kinds = strings(&batch, "embedder_kind");
    let ckpt = strings(&batch, "checkpoint_sha256");
    if matches!(kinds[0].as_deref(), Some("tcn" | "supervised"))
        && ckpt[0].as_deref().is_none_or(|c| c.len() != 64)
    {
        r.problems
            .push("provenance: a trained embedder without its checkpoint's sha256".into());
    }
    Ok(r)
}

/// The rows against the suite's own trials: the same set, with the suite's seeds and protocol.
fn check_trials(
    batch: &RecordBatch,
    suite: &Suite,
    trials: &[phasebench_eval::harness::TrialSpec],
    r: &mut Report,
) {
    let index = u64s(batch, "trial");
    let world = u64s(batch, "world_seed");
    let reference = u32s(batch, "reference_index");
    let reference_seed = u64s(batch, "reference_seed");
    let goal = u32s(batch, "goal_phase");
    let initial = u32s(batch, "initial_count");
    let seeds = suite.reference_seeds();
    let mut rows: BTreeMap<u64, usize> = BTreeMap::new();
    for (i, t) in index.iter().enumerate() {
        if rows.insert(*t, i).is_some() {
            r.problems.push(format!("trial {t} appears twice"));
        }
    }
    let missing: Vec<u64> = trials
        .iter()
        .map(|t| t.index)
        .filter(|t| !rows.contains_key(t))
        .collect();
    if !missing.is_empty() {
        r.problems.push(format!(
            "{} of the selection's {} trials are missing (first: {:?})",
            missing.len(),
            trials.len(),
            &missing[..missing.len().min(5)]
        ));
    }
    let wanted: std::collections::BTreeSet<u64> = trials.iter().map(|t| t.index).collect();
    let extra: Vec<u64> = index
        .iter()
        .copied()
        .filter(|t| !wanted.contains(t))
        .collect();
    if !extra.is_empty() {
        r.problems.push(format!(
            "{} trials are not in the selection (first: {:?})",
            extra.len(),
            &extra[..extra.len().min(5)]
        ));
    }
    for t in trials {
        let Some(&i) = rows.get(&t.index) else {
            continue;
        };
        let checks: [(&str, u64, u64); 5] = [
            ("world_seed", world[i], t.seed),
            (
                "reference_index",
                u64::from(reference[i]),
                t.reference as u64,
            ),
            (
                "reference_seed",
                reference_seed[i],
                seeds.get(t.reference).copied().unwrap_or(u64::MAX),
            ),
            ("goal_phase", u64::from(goal[i]), u64::from(t.goal_phase)),
            (
                "initial_count",
                u64::from(initial[i]),
                u64::from(t.initial_count),
            ),
        ];
        for (column, have, want) in checks {
            if have != want {
                r.problems.push(format!(
                    "trial {}, column {column}: {have}, the suite's is {want}",
                    t.index
                ));
            }
        }
    }
}

/// The outcome columns a re-run must reproduce: per trial, `(final_count, steps, stop_reason)`.
pub fn outcomes(batch: &RecordBatch) -> BTreeMap<u64, (u32, u32, String)> {
    let index = u64s(batch, "trial");
    let fin = u32s(batch, "final_count");
    let steps = u32s(batch, "steps");
    let stop = strings(batch, "stop_reason");
    index
        .iter()
        .enumerate()
        .map(|(i, t)| (*t, (fin[i], steps[i], stop[i].clone().unwrap_or_default())))
        .collect()
}

/// The selection that re-runs about `n` trials of the selection `batch` (read from `path`)
/// holds: one shard of it.
pub fn sample_selection(
    path: &Path,
    batch: &RecordBatch,
    n: usize,
) -> Result<(Suite, Selection), ResultsError> {
    let fail = |m: String| ResultsError::File {
        path: path.display().to_string(),
        message: m,
    };
    let (id, selection, _) = claimed(batch).ok_or_else(|| fail("no rows".into()))?;
    let suite = Suite::built_in(&id).map_err(|e| fail(e.to_string()))?;
    let total = suite
        .trials(Selection {
            shard_index: 0,
            num_shards: 1,
            ..selection
        })
        .map_err(|e| fail(e.to_string()))?
        .len();
    let shards = u32::try_from((total / n.max(1)).max(1)).unwrap_or(u32::MAX);
    Ok((
        suite,
        Selection {
            tasks_per_goal: selection.tasks_per_goal,
            shard_index: 0,
            num_shards: shards,
        },
    ))
}

/// Compares re-run outcomes with the file's: one problem line per trial that differs, and
/// the trials that did.
pub fn compare(original: &RecordBatch, rerun: &RecordBatch) -> (Vec<String>, Vec<u64>) {
    let a = outcomes(original);
    outcomes(rerun)
        .into_iter()
        .filter_map(|(t, b)| match a.get(&t) {
            None => Some((format!("trial {t}: re-run but not in the file"), t)),
            Some(x) if *x != b => Some((
                format!(
                    "trial {t}: the file says final {} after {} steps ({}), the re-run {} after {} steps ({})",
                    x.0, x.1, x.2, b.0, b.1, b.2
                ),
                t,
            )),
            Some(_) => None,
        })
        .unzip()
}

/// The `format` of a [`RerunRecord`].
pub const RERUN_FORMAT: &str = "phasebench.rerun";
/// The record's version: 2 adds `file_weights_sha256` (version 1 records still read, the
/// field recovered from their first problem line).
pub const RERUN_VERSION: u32 = 2;

/// What a spot re-run of a result file found (`phasebench leaderboard verify FILE --rerun N
/// --record DIR` writes it to `DIR/rerun-<results_sha256>.json`). The leaderboard and the site
/// read records found beside the result files and mark the rows they stand for: a record is
/// about the exact bytes it names, so a changed file loses its mark.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RerunRecord {
    /// [`RERUN_FORMAT`].
    pub format: String,
    /// [`RERUN_VERSION`].
    pub version: u32,
    /// The result file as it was named to `verify` (for people; the digest is what binds).
    pub results_file: String,
    /// SHA-256 of the result file's bytes.
    pub results_sha256: String,
    /// The embedder spec the file names (data: shown escaped, never run).
    pub embedder: String,
    /// The embedder that re-ran: the file's built-in one, or the verifier's `--embedder`
    /// (`None` in records written before the verifier named it).
    #[serde(default)]
    pub ran: Option<String>,
    /// The weights digest of the embedder that re-ran (`None` for untrained kinds).
    pub weights_sha256: Option<String>,
    /// The weights digest the result file names (`None` for untrained kinds and format-1
    /// result files).
    #[serde(default)]
    pub file_weights_sha256: Option<String>,
    /// The trials re-run, ascending.
    pub trials: Vec<u64>,
    /// The re-run trials whose outcome (final count, steps, stop reason) differed.
    pub differing: Vec<u64>,
    /// What differed, one line each; a weights mismatch comes first.
    pub problems: Vec<String>,
    /// Who re-ran them: the re-run's own provenance.
    pub provenance: results::Provenance,
}

impl RerunRecord {
    /// Re-run trials that agreed with the file: none when other weights ran.
    pub fn agreed(&self) -> usize {
        if self.weights_mismatch() {
            0
        } else {
            self.trials.len() - self.differing.len()
        }
    }

    /// Whether the re-run's weights are not the file's.
    pub fn weights_mismatch(&self) -> bool {
        matches!(
            (&self.file_weights_sha256, &self.weights_sha256),
            (Some(file), Some(here)) if file != here
        )
    }

    /// The record's file name: `rerun-<results_sha256>.json`.
    pub fn file_name(&self) -> String {
        record_name(&self.results_sha256)
    }

    /// Writes the record into `dir` (created) through a temporary name; an existing record of
    /// the same file is replaced only with `force`.
    pub fn write(&self, dir: &Path, force: bool) -> Result<std::path::PathBuf, ResultsError> {
        let path = dir.join(self.file_name());
        if path.exists() && !force {
            return Err(file_err(
                &path,
                "already exists; pass --force to replace it",
            ));
        }
        let err = |e| file_err(&path, e);
        phasebench_dataset::fsutil::create_dir_all(dir).map_err(err)?;
        phasebench_dataset::fsutil::write_json_atomic(&path, self).map_err(err)?;
        Ok(path)
    }

    /// Reads a record, refusing another format or version, and a file name that is not its
    /// own digest (a record copied beside another file).
    pub fn read(path: &Path) -> Result<Self, ResultsError> {
        let err = |message: String| file_err(path, message);
        let text = std::fs::read_to_string(path).map_err(|e| err(e.to_string()))?;
        let mut r: Self =
            serde_json::from_str(&text).map_err(|e| err(format!("not a re-run record: {e}")))?;
        if r.format == RERUN_FORMAT && r.version == 1 {
            // Version 1 named the file's weights only in its first problem line, and only when
            // they differed from the re-run's.
            r.file_weights_sha256 = r
                .problems
                .first()
                .and_then(|p| p.strip_prefix(WEIGHTS_PROBLEM))
                .and_then(|rest| rest.split(',').next())
                .map(str::to_string)
                .or_else(|| r.weights_sha256.clone());
            r.version = RERUN_VERSION;
        }
        if r.format != RERUN_FORMAT || r.version != RERUN_VERSION {
            return Err(err(format!(
                "format {:?} version {} (this build reads {RERUN_FORMAT:?} version {RERUN_VERSION})",
                r.format, r.version
            )));
        }
        let named = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if named != r.file_name() || r.results_sha256.len() != 64 {
            return Err(err(format!(
                "names result file digest {} but is called {named}",
                r.results_sha256.chars().take(64).collect::<String>()
            )));
        }
        let ran: std::collections::BTreeSet<u64> = r.trials.iter().copied().collect();
        if ran.len() != r.trials.len() || r.differing.iter().any(|t| !ran.contains(t)) {
            return Err(err(
                "lists a trial twice, or a differing trial it did not re-run".into(),
            ));
        }
        Ok(r)
    }
}

/// How a record's problem line about other weights begins.
const WEIGHTS_PROBLEM: &str = "weights_sha256: the file's weights are ";

/// `rerun-<results_sha256>.json`.
pub fn record_name(results_sha256: &str) -> String {
    format!("rerun-{results_sha256}.json")
}

/// Whether a file name is a re-run record's.
pub fn is_record_name(name: &str) -> bool {
    name.strip_prefix("rerun-")
        .and_then(|n| n.strip_suffix(".json"))
        .is_some_and(|h| h.len() == 64 && h.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// SHA-256 of a file's bytes, hex (streamed: the one file hash, `manifest::hash_file`).
pub fn file_sha256(path: &Path) -> Result<String, ResultsError> {
    phasebench_dataset::manifest::hash_file(path)
        .map(|(_, sha)| sha)
        .map_err(|e| match e {
            phasebench_dataset::DatasetError::Io { source, .. } => file_err(path, source),
            other => file_err(path, other),
        })
}

/// Why differing trials may be the renderer's, from the `hardware` provenance of the file and
/// of the re-run (`...; renderer NAME[ via BACKEND]`): `None` when both name the same one.
/// Files written before the backend was recorded name only the adapter, and llvmpipe is one
/// name on GL and on Vulkan (lavapipe), which rasterize edges differently.
pub fn renderer_note(file_hardware: &str, rerun_hardware: &str) -> Option<String> {
    let (file, here) = (
        results::hardware_renderer(file_hardware)?,
        results::hardware_renderer(rerun_hardware)?,
    );
    if file == here {
        return None;
    }
    let advice = "set WGPU_BACKEND (gl, vulkan) or WGPU_ADAPTER_NAME to re-run on the file's";
    Some(if here.starts_with(&format!("{file} via ")) {
        format!(
            "the file names its renderer {file:?} without a backend, this re-run drew with \
             {here:?}: a rasterizer's edges differ between backends, so {advice}"
        )
    } else {
        format!(
            "the file was rendered by {file:?}, this re-run by {here:?}: images differ \
             between renderers, so {advice}"
        )
    })
}

/// Why differing trials may be the convolution kernels', from the `hardware` provenance of
/// the file and of the re-run (`...; kernels K; ...`): `None` when both name the same kernels
/// or the file does not say (written before they were recorded). Two kernels sum in different
/// orders, and an embedding a rounding apart can pick another neighbour, so another reference
/// frame, near a decision boundary.
pub fn kernels_note(file_hardware: &str, rerun_hardware: &str) -> Option<String> {
    let (file, here) = (
        results::hardware_kernels(file_hardware)?,
        results::hardware_kernels(rerun_hardware)?,
    );
    (file != here).then(|| {
        format!(
            "the file's convolutions ran on the {file:?} kernels, this re-run's on {here:?}: \
             they round differently, so set PHASEBENCH_KERNELS={file} to re-run on the file's"
        )
    })
}

/// Why a spot re-run was refused before anything ran. A result file is untrusted data: the
/// embedder it names is shown (escaped), never executed, fetched or opened.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{}: {message}", file.display())]
pub struct RerunRefused {
    /// The result file.
    pub file: std::path::PathBuf,
    /// What was refused and the command line that re-runs it explicitly.
    pub message: String,
}

/// Why a spot re-run did not come back.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// Refused before anything ran.
    #[error(transparent)]
    Refused(#[from] RerunRefused),
    /// The re-run itself failed.
    #[error(transparent)]
    Run(#[from] crate::run::RunError),
    /// The result file could not be read.
    #[error(transparent)]
    Results(#[from] ResultsError),
    /// The verifier's embedder could not be loaded.
    #[error(transparent)]
    Embedder(#[from] phasebench_eval::embedder::EmbedError),
}

/// The embedder a spot re-run may run: a built-in one named by the file (`oracle`, `pixels`,
/// `random-init`: code of this build, taking no path or command), or the verifier's own
/// `--embedder` (`given`), of the file's kind, and for a trained embedder with the file's
/// checkpoint and weights digests. Nothing the file names is executed, fetched or opened here:
/// its spec is only parsed (a pure function) and compared.
///
/// `given` is the verifier's spec as given and resolved (a `tcn:URL` already fetched by the
/// caller); `image_size` is the suite's, for loading it. Returns the spec to run.
pub fn rerun_embedder(
    path: &Path,
    original: &RecordBatch,
    n: usize,
    given: Option<(&str, &EmbedderSpec)>,
    image_size: u32,
) -> Result<EmbedderSpec, RerunError> {
    use phasebench_dataset::text::printable;
    let first = |name: &str| strings(original, name).first().cloned().flatten();
    let spec = first("embedder").unwrap_or_default();
    let refuse = |message: String| {
        RerunError::Refused(RerunRefused {
            file: path.to_path_buf(),
            message,
        })
    };
    let shown = format!("\"{}\"", printable(&spec));
    let parsed: EmbedderSpec = spec.parse().map_err(|e| {
        refuse(format!(
            "its embedder {shown} is not an embedder spec ({e})"
        ))
    })?;
    let command = |flag: &str| {
        format!(
            "phasebench leaderboard verify {} --rerun {n} --embedder {flag}",
            path.display()
        )
    };
    let kind_of = |s: &EmbedderSpec| match s {
        EmbedderSpec::Tcn { .. } => "tcn",
        EmbedderSpec::External { .. } => "external",
        _ => "built-in",
    };
    let Some(given) = given else {
        return match parsed {
            EmbedderSpec::Tcn { .. } => Err(refuse(format!(
                "names the trained embedder {shown}; a re-run never loads a checkpoint a result \
                 file names. Re-run it with the checkpoint you trust (its digests must be the \
                 file's, checkpoint {}): {}",
                first("checkpoint_sha256").as_deref().unwrap_or("-"),
                command("tcn:DIR|URL")
            ))),
            EmbedderSpec::External { .. } => Err(refuse(format!(
                "names the external embedder {shown}; a re-run never runs a command a result \
                 file names. Re-run it with a command you wrote: {}",
                command("external:CMD")
            ))),
            builtin => Ok(builtin),
        };
    };
    let (given, mine) = (given.0, given.1.clone());
    if kind_of(&mine) != kind_of(&parsed) || (kind_of(&mine) == "built-in" && mine != parsed) {
        return Err(refuse(format!(
            "names the embedder {shown}; --embedder {} is another kind of embedder",
            printable(given)
        )));
    }
    if let EmbedderSpec::Tcn { .. } = mine {
        let (_, info) =
            phasebench_eval::embedder::load_named(&mine, given, [image_size, image_size])?;
        let want = (first("checkpoint_sha256"), first("weights_sha256"));
        if want.0.is_none() && want.1.is_none() {
            return Err(refuse(format!(
                "names the trained embedder {shown} without a checkpoint or weights digest: \
                 nothing binds it to the checkpoint --embedder {given} names"
            )));
        }
        for (what, file, here) in [
            ("checkpoint", &want.0, &info.checkpoint_sha256),
            ("weights", &want.1, &info.weights_sha256),
        ] {
            if let Some(file) = file
                && Some(file) != here.as_ref()
            {
                return Err(refuse(format!(
                    "its {what} sha256 is {file}; --embedder {given} has {}: a re-run with \
                     another checkpoint proves nothing about the file",
                    here.as_deref().unwrap_or("none")
                )));
            }
        }
    }
    Ok(mine)
}

/// Re-runs about `n` trials of the file's selection, writing into `scratch`, and compares
/// outcomes with the file's. What runs is [`rerun_embedder`]'s choice: the file's built-in
/// embedder, or the verifier's own `given` one; never a checkpoint, URL or command the file
/// names.
pub fn rerun_sample(
    path: &Path,
    n: usize,
    given: Option<(&str, &EmbedderSpec)>,
    git_commit: &str,
    scratch: &Path,
) -> Result<RerunRecord, RerunError> {
    let results_sha256 = file_sha256(path)?;
    let original = results::read(path)?;
    let spec = strings(&original, "embedder")
        .first()
        .cloned()
        .flatten()
        .unwrap_or_default();
    let (suite, selection) = sample_selection(path, &original, n)?;
    let embedder = rerun_embedder(path, &original, n, given, suite.spec.image_size)?;
    let options = crate::run::RunOptions {
        selection,
        embedder: embedder.clone(),
        embedder_name: spec.clone(),
        concurrency: 16,
        threads: std::thread::available_parallelism().map_or(1, usize::from),
        msaa: 4,
        git_commit: git_commit.to_string(),
        log_rollouts: None,
        mode: phasebench_dataset::RunMode::Replace,
    };
    let out = crate::run::run_suite(&suite, &options, scratch, &mut |_, _| {})?;
    let rerun = results::read(&out.results)?;
    let (mut problems, differing) = compare(&original, &rerun);
    // The weights that ran (format 2): a re-run with other weights proves nothing about them.
    let weights = |b: &RecordBatch| strings(b, "weights_sha256").first().cloned().flatten();
    if let (Some(file), Some(here)) = (weights(&original), weights(&rerun))
        && file != here
    {
        problems.insert(
            0,
            format!("{WEIGHTS_PROBLEM}{file}, the embedder re-run here has {here}"),
        );
    }
    let first = |name: &str| {
        strings(&rerun, name)
            .first()
            .cloned()
            .flatten()
            .unwrap_or_default()
    };
    if !differing.is_empty() {
        let file_hardware = strings(&original, "hardware")
            .first()
            .cloned()
            .flatten()
            .unwrap_or_default();
        problems.extend(renderer_note(&file_hardware, &first("hardware")));
        problems.extend(kernels_note(&file_hardware, &first("hardware")));
    }
    Ok(RerunRecord {
        format: RERUN_FORMAT.into(),
        version: RERUN_VERSION,
        results_file: path.display().to_string(),
        results_sha256,
        ran: Some(given.map_or_else(|| spec.clone(), |(name, _)| name.to_string())),
        embedder: spec,
        weights_sha256: weights(&rerun),
        file_weights_sha256: weights(&original),
        trials: outcomes(&rerun).into_keys().collect(),
        differing,
        problems,
        provenance: results::Provenance {
            phasebench_version: first("phasebench_version"),
            git_commit: first("git_commit"),
            date: first("date"),
            hardware: first("hardware"),
        },
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_renderer_change_is_named_only_when_the_renderers_differ() {
        let hw = |r: &str| format!("AMD EPYC; 2 cores; renderer {r}");
        let gl = hw("llvmpipe (LLVM 15.0.6, 256 bits) via Gl");
        let vk = hw("llvmpipe (LLVM 15.0.6, 256 bits) via Vulkan");
        let old = hw("llvmpipe (LLVM 15.0.6, 256 bits)");
        assert_eq!(renderer_note(&gl, &gl), None);
        let note = renderer_note(&gl, &vk).unwrap();
        assert!(
            note.contains("via Gl") && note.contains("via Vulkan"),
            "{note}"
        );
        let note = renderer_note(&old, &vk).unwrap();
        assert!(note.contains("without a backend"), "{note}");
        assert_eq!(renderer_note("test", &gl), None);
    }

    #[test]
    fn a_kernels_change_is_named_only_when_both_files_record_different_kernels() {
        let hw = |k: &str| format!("AMD EPYC; 2 cores; kernels {k}; renderer llvmpipe via Gl");
        let old = "AMD EPYC; 2 cores; renderer llvmpipe via Gl";
        assert_eq!(kernels_note(&hw("avx2"), &hw("avx2")), None);
        assert_eq!(kernels_note(old, &hw("avx2")), None);
        let note = kernels_note(&hw("gemm"), &hw("avx2")).unwrap();
        assert!(
            note.contains("\"gemm\"") && note.contains("PHASEBENCH_KERNELS=gemm"),
            "{note}"
        );
        // The renderer is still found after the kernels.
        assert_eq!(renderer_note(&hw("gemm"), &hw("avx2")), None);
    }

    use super::*;

    fn committed() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results/counting-v2-oracle/results.parquet")
    }

    #[test]
    fn a_committed_file_passes_and_a_truncated_or_doctored_one_is_named() {
        let r = check(&committed()).unwrap();
        assert!(r.ok(), "{:?}", r.problems);
        let batch = results::read(&committed()).unwrap();
        let dir = tempfile::tempdir().unwrap();

        // Half the rows: the missing trials are reported.
        let half = dir.path().join("half.parquet");
        results::write(&half, &batch.slice(0, 400)).unwrap();
        let r = check(&half).unwrap();
        assert!(
            r.problems
                .iter()
                .any(|p| p.contains("400 of the selection's 800 trials are missing")),
            "{:?}",
            r.problems
        );

        // A world seed changed: the trial's protocol no longer matches the suite's.
        let mut columns = batch.columns().to_vec();
        let i = batch.schema().index_of("world_seed").unwrap();
        let mut seeds = u64s(&batch, "world_seed");
        seeds[3] ^= 1;
        columns[i] = std::sync::Arc::new(arrow::array::UInt64Array::from(seeds));
        let doctored = RecordBatch::try_new(batch.schema(), columns).unwrap();
        let path = dir.path().join("doctored.parquet");
        results::write(&path, &doctored).unwrap();
        let r = check(&path).unwrap();
        let trial = u64s(&batch, "trial")[3];
        assert_eq!(
            r.problems,
            vec![format!(
                "trial {trial}, column world_seed: {}, the suite's is {}",
                u64s(&doctored, "world_seed")[3],
                u64s(&batch, "world_seed")[3]
            )]
        );

        // A trial duplicated in place of another: both named.
        let mut order: Vec<u32> = (0..800).collect();
        order[10] = 11;
        let duplicated =
            arrow::compute::take_record_batch(&batch, &arrow::array::UInt32Array::from(order))
                .unwrap();
        let path = dir.path().join("duplicated.parquet");
        results::write(&path, &duplicated).unwrap();
        let r = check(&path).unwrap();
        let trials = u64s(&batch, "trial");
        assert!(
            r.problems
                .contains(&format!("trial {} appears twice", trials[11]))
                && r.problems.iter().any(|p| p
                    .contains("1 of the selection's 800 trials are missing")
                    && p.contains(&trials[10].to_string())),
            "{:?}",
            r.problems
        );

        // A truncated file: an error naming it, never a partial read.
        let bytes = std::fs::read(committed()).unwrap();
        let cut = dir.path().join("cut.parquet");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let e = check(&cut).unwrap_err().to_string();
        assert!(e.contains("cut.parquet"), "{e}");

        // A NaN time: the trial and the column.
        let mut times = vec![0.5f64; 800];
        times[7] = f64::NAN;
        let mut columns = batch.columns().to_vec();
        columns[batch.schema().index_of("render_s").unwrap()] =
            std::sync::Arc::new(arrow::array::Float64Array::from(times));
        let path = dir.path().join("nan.parquet");
        results::write(
            &path,
            &RecordBatch::try_new(batch.schema(), columns).unwrap(),
        )
        .unwrap();
        let r = check(&path).unwrap();
        assert!(
            r.problems.len() == 1
                && r.problems[0].starts_with(&format!("trial {}, column render_s: NaN", trials[7])),
            "{:?}",
            r.problems
        );
    }

    #[test]
    fn a_spot_rerun_agrees_with_an_honest_file_names_a_doctored_trial_and_is_recorded() {
        let dir = tempfile::tempdir().unwrap();
        let record = rerun_sample(&committed(), 2, None, "test", &dir.path().join("a")).unwrap();
        assert_eq!(record.trials.len(), 2, "800 trials in 400 shards: shard 0");
        assert_eq!((record.agreed(), record.problems.len()), (2, 0));
        assert_eq!(record.results_sha256, file_sha256(&committed()).unwrap());
        assert_eq!(record.weights_sha256, None, "the oracle has no weights");
        let written = record.write(&dir.path().join("records"), false).unwrap();
        assert!(is_record_name(
            written.file_name().unwrap().to_str().unwrap()
        ));
        assert_eq!(RerunRecord::read(&written).unwrap(), record);

        // The first re-run trial's final count edited: the re-run names it.
        let batch = results::read(&committed()).unwrap();
        let row = u64s(&batch, "trial")
            .iter()
            .position(|t| *t == record.trials[0])
            .unwrap();
        let i = batch.schema().index_of("final_count").unwrap();
        let mut finals = u32s(&batch, "final_count");
        finals[row] += 1;
        let mut columns = batch.columns().to_vec();
        columns[i] = std::sync::Arc::new(arrow::array::UInt32Array::from(finals));
        let doctored = dir.path().join("doctored.parquet");
        results::write(
            &doctored,
            &RecordBatch::try_new(batch.schema(), columns).unwrap(),
        )
        .unwrap();
        let r = rerun_sample(&doctored, 2, None, "test", &dir.path().join("b")).unwrap();
        assert_eq!(r.differing, vec![record.trials[0]]);
        assert_eq!(r.agreed(), 1);
        assert!(
            r.problems[0].starts_with(&format!("trial {}: the file says final", record.trials[0])),
            "{:?}",
            r.problems
        );
        assert_ne!(r.results_sha256, record.results_sha256);
    }

    #[test]
    fn other_weights_agree_on_nothing_and_a_version_1_record_still_says_so() {
        let dir = tempfile::tempdir().unwrap();
        let record = RerunRecord {
            format: RERUN_FORMAT.into(),
            version: RERUN_VERSION,
            results_file: "r.parquet".into(),
            results_sha256: "a".repeat(64),
            embedder: "tcn:models/x".into(),
            ran: Some("tcn:models/x".into()),
            weights_sha256: Some("1".repeat(64)),
            file_weights_sha256: Some("1".repeat(64)),
            trials: vec![0, 1, 2],
            differing: vec![2],
            problems: vec!["trial 2: differs".into()],
            provenance: results::Provenance {
                phasebench_version: "0.1.0".into(),
                git_commit: "abc".into(),
                date: "2026-12-18T00:00:00Z".into(),
                hardware: "test".into(),
            },
        };
        assert!(!record.weights_mismatch());
        assert_eq!(record.agreed(), 2);
        let other = RerunRecord {
            file_weights_sha256: Some("2".repeat(64)),
            ..record.clone()
        };
        assert!(other.weights_mismatch());
        assert_eq!(
            other.agreed(),
            0,
            "other weights prove nothing about the file's"
        );

        // Version 1 had no file_weights_sha256: the first problem line named other weights.
        let v1 = |problems: Vec<String>| {
            let mut value = serde_json::to_value(RerunRecord {
                problems,
                ..record.clone()
            })
            .unwrap();
            let object = value.as_object_mut().unwrap();
            object.remove("file_weights_sha256");
            object.insert("version".into(), 1.into());
            let path = dir.path().join(record.file_name());
            std::fs::write(&path, value.to_string()).unwrap();
            RerunRecord::read(&path).unwrap()
        };
        let agreed = v1(record.problems.clone());
        assert_eq!((agreed.version, agreed.agreed()), (RERUN_VERSION, 2));
        let mismatch = v1(vec![
            format!(
                "{WEIGHTS_PROBLEM}{}, the embedder re-run here has {}",
                "2".repeat(64),
                "1".repeat(64)
            ),
            "trial 2: differs".into(),
        ]);
        assert_eq!(mismatch.file_weights_sha256, Some("2".repeat(64)));
        assert_eq!(mismatch.agreed(), 0);
    }
}
