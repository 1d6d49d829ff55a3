//! The leaderboard's files and text: `leaderboard.json` (the [`Leaderboard`] itself),
//! `leaderboard.parquet` (long format: one row per table, embedder and metric),
//! `leaderboard.md`, and how values are shown.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, RecordBatch, StringArray, UInt64Array};
use arrow::datatypes::{DataType, Field, Schema};

use super::{
    Estimate, LEADERBOARD_FORMAT, LEADERBOARD_READ_FORMATS, Leaderboard, LeaderboardError, Row,
    Table, file_err,
};

/// Decimals a value is shown with: 1 from 10 up, else 3.
fn digits(v: f64) -> usize {
    if v.abs() >= 10.0 { 1 } else { 3 }
}

/// A value as the Markdown table and the site show it (`n/a` where undefined).
pub fn fmt_value(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.*}", digits(v))
    } else {
        "n/a".into()
    }
}

/// An estimate with its interval (the value's decimals) and where it is taken.
pub(super) fn fmt_estimate(e: &Estimate) -> String {
    if !e.value.is_finite() {
        return "n/a (undefined)".into();
    }
    let digits = digits(e.value);
    let mut s = fmt_value(e.value);
    if let (Some(lo), Some(hi)) = (e.ci_low, e.ci_high) {
        s += &format!(" [{lo:.digits$}, {hi:.digits$}]");
    }
    if let Some(at) = &e.at {
        s += &format!(" ({at})");
    }
    s
}

/// A row's paired difference to rank 1 ([`Row::versus_first`]): `-0.014 [-0.026, -0.001]`,
/// `-` for rank 1, `n/a (not paired)` where the rows share no per-unit values.
pub fn versus_first_cell(r: &Row) -> String {
    match &r.versus_first {
        _ if r.rank == 1 => "-".into(),
        Some(d) if d.value.is_finite() => {
            let digits = digits(d.value);
            let mut s = format!("{:+.*}", digits, d.value);
            if let (Some(lo), Some(hi)) = (d.ci_low, d.ci_high) {
                s += &format!(" [{lo:+.digits$}, {hi:+.digits$}]");
            }
            s
        }
        _ => "n/a (not paired)".into(),
    }
}

/// The header of the paired-difference column: `exact success vs rank 1 (paired)`.
pub fn versus_first_label(t: &Table) -> String {
    format!(
        "{} vs rank 1 (paired)",
        t.metrics
            .first()
            .map_or("first metric", |m| m.label.as_str())
    )
}

/// The trials, and what re-runs found: `800 (re-run 16/16 agreed)`.
pub fn trials_cell(r: &Row) -> String {
    match &r.rerun {
        Some(m) => format!("{} (re-run {})", r.trials, m.summary()),
        None => r.trials.to_string(),
    }
}

impl Leaderboard {
    /// Markdown: one table per suite, with the intervals in brackets.
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "<!-- phasebench leaderboard format {}; {:.0} % stratified bootstrap intervals, {} resamples, seed {} -->\n",
            self.format,
            self.options.confidence * 100.0,
            self.options.resamples,
            self.options.seed
        );
        for t in &self.tables {
            out += &format!("\n## {}\n\n{}\n\n", t.id, t.caption());
            out += "| rank | embedder | kind | variant | trials |";
            for m in &t.metrics {
                out += &format!(" {} |", m.label.replace('|', "\\|"));
            }
            out += &format!(" {} |", versus_first_label(t).replace('|', "\\|"));
            out += "\n|---|---|---|---|---|";
            out += &"---|".repeat(t.metrics.len() + 1);
            out += "\n";
            for r in &t.rows {
                out += &format!(
                    "| {} | `{}` | {} | {} | {} |",
                    r.rank,
                    cell(&r.embedder.spec).replace('`', "'"),
                    cell(&r.embedder.kind),
                    cell(r.embedder.variant.as_deref().unwrap_or("-")),
                    trials_cell(r)
                );
                for v in &r.values {
                    out += &format!(" {} |", fmt_estimate(v));
                }
                out += &format!(" {} |", versus_first_cell(r));
                out += "\n";
            }
        }
        out
    }

    /// Long format for Parquet: one row per (table, embedder, metric), and for each row with a
    /// paired difference to rank 1 one more, metric `<first metric>_vs_rank1`. Columns: the text
    /// columns (`at`, `checkpoint_sha256`, `dataset`, `embedder`, `embedder_kind`, `kind`,
    /// `metric`, `suite_sha256`, `table`, `task`, `training_data`, `variant`,
    /// `weights_sha256`; nullable utf8), then `ci_high`, `ci_low`, `value` (nullable f64), then
    /// `rank`, `rerun_agreed`, `rerun_trials`, `resamples`, `seed`, `suite_version`,
    /// `tasks_per_goal`, `trials` (u64; 0 where a table or row has none); the schema carries
    /// `phasebench.leaderboard_format`.
    fn to_batch(&self) -> Result<RecordBatch, arrow::error::ArrowError> {
        let mut text: BTreeMap<&str, Vec<Option<String>>> = BTreeMap::new();
        let mut num: BTreeMap<&str, Vec<Option<f64>>> = BTreeMap::new();
        let mut ints: BTreeMap<&str, Vec<u64>> = BTreeMap::new();
        for t in &self.tables {
            for r in &t.rows {
                let versus = r.versus_first.as_ref().map(|d| {
                    let name = t.metrics.first().map_or("first", |m| m.name.as_str());
                    (format!("{name}_vs_rank1"), d)
                });
                let cells = t
                    .metrics
                    .iter()
                    .map(|m| m.name.clone())
                    .zip(&r.values)
                    .chain(versus);
                for (m, v) in cells {
                    let mut push =
                        |k: &'static str, v: Option<String>| text.entry(k).or_default().push(v);
                    push("table", Some(t.id.clone()));
                    push("kind", Some(t.kind.clone()));
                    push("task", Some(t.task.clone()));
                    push("suite_sha256", t.suite_sha256.clone());
                    push("dataset", t.dataset.clone());
                    push("embedder", Some(r.embedder.spec.clone()));
                    push("embedder_kind", Some(r.embedder.kind.clone()));
                    push("checkpoint_sha256", r.embedder.checkpoint_sha256.clone());
                    push("weights_sha256", r.embedder.weights_sha256.clone());
                    push("variant", r.embedder.variant.clone());
                    push("training_data", r.embedder.training_data.clone());
                    push("metric", Some(m));
                    push("at", v.at.clone());
                    let mut f = |k: &'static str, v: Option<f64>| num.entry(k).or_default().push(v);
                    f("value", Some(v.value));
                    f("ci_low", v.ci_low);
                    f("ci_high", v.ci_high);
                    let mut i = |k: &'static str, v: u64| ints.entry(k).or_default().push(v);
                    i("rank", r.rank as u64);
                    i("trials", r.trials as u64);
                    let (ran, agreed) = r.rerun.as_ref().map_or((0, 0), |m| (m.trials, m.agreed));
                    i("rerun_trials", ran as u64);
                    i("rerun_agreed", agreed as u64);
                    i("suite_version", u64::from(t.suite_version.unwrap_or(0)));
                    i("tasks_per_goal", u64::from(t.tasks_per_goal.unwrap_or(0)));
                    i("resamples", self.options.resamples as u64);
                    i("seed", self.options.seed);
                }
            }
        }
        let mut fields = Vec::new();
        let mut columns: Vec<ArrayRef> = Vec::new();
        for (k, v) in text {
            fields.push(Field::new(k, DataType::Utf8, true));
            columns.push(Arc::new(StringArray::from(v)));
        }
        for (k, v) in num {
            fields.push(Field::new(k, DataType::Float64, true));
            columns.push(Arc::new(Float64Array::from(v)));
        }
        for (k, v) in ints {
            fields.push(Field::new(k, DataType::UInt64, false));
            columns.push(Arc::new(UInt64Array::from(v)));
        }
        let metadata = [(
            "phasebench.leaderboard_format".to_string(),
            LEADERBOARD_FORMAT.to_string(),
        )];
        let schema = Schema::new_with_metadata(fields, metadata.into_iter().collect());
        RecordBatch::try_new(Arc::new(schema), columns)
    }

    /// Writes `leaderboard.json`, `leaderboard.parquet` and `leaderboard.md` into `dir`
    /// (each through a temporary name). Refuses to replace them without `force`.
    pub fn write(&self, dir: &Path, force: bool) -> Result<Vec<PathBuf>, LeaderboardError> {
        let paths =
            ["leaderboard.json", "leaderboard.parquet", "leaderboard.md"].map(|n| dir.join(n));
        prepare_outputs(dir, &paths, force)?;
        phasebench_dataset::fsutil::write_json_atomic(&paths[0], self)
            .map_err(|e| file_err(&paths[0], e))?;
        let batch = self.to_batch().map_err(|e| file_err(&paths[1], e))?;
        crate::results::write(&paths[1], &batch)?;
        write_text(&paths[2], &self.to_markdown())?;
        Ok(paths.to_vec())
    }

    /// Reads a `leaderboard.json`.
    pub fn read(path: &Path) -> Result<Self, LeaderboardError> {
        let text = std::fs::read_to_string(path).map_err(|e| file_err(path, e))?;
        let lb: Self = serde_json::from_str(&text).map_err(|e| file_err(path, e))?;
        if !LEADERBOARD_READ_FORMATS.contains(&lb.format.as_str()) {
            return Err(file_err(
                path,
                format!(
                    "leaderboard format {} (this phasebench reads {})",
                    lb.format,
                    LEADERBOARD_READ_FORMATS.join(" and ")
                ),
            ));
        }
        Ok(lb)
    }
}

impl Table {
    /// One line on what the table ranks.
    pub fn caption(&self) -> String {
        match self.kind.as_str() {
            "offline" => format!(
                "Offline progress metrics on {} split `{}` (trials = query/reference pairs).",
                self.dataset.as_deref().unwrap_or("?"),
                self.split.as_deref().unwrap_or("?")
            ),
            _ => format!(
                "Closed-loop suite `{}` (version {}, spec sha256 `{}…`){}.",
                self.id,
                self.suite_version.unwrap_or(0),
                &self.suite_sha256.as_deref().unwrap_or("")
                    [..12.min(self.suite_sha256.as_deref().map_or(0, str::len))],
                match self.tasks_per_goal {
                    Some(n) => format!(", reduced to {n} trials per goal"),
                    None => String::new(),
                }
            ),
        }
    }
}

/// Text from a result file as one Markdown table cell: escaped for a terminal
/// ([`phasebench_dataset::text::printable`]) and unable to end the cell.
pub(super) fn cell(s: &str) -> String {
    phasebench_dataset::text::printable(s).replace('|', "\\|")
}

/// Refuses to replace any of `paths` unless `force`, then creates `dir`: the first step of
/// writing a leaderboard's or a scorecard's files.
pub(super) fn prepare_outputs(
    dir: &Path,
    paths: &[PathBuf],
    force: bool,
) -> Result<(), LeaderboardError> {
    if !force && let Some(p) = paths.iter().find(|p| p.exists()) {
        return Err(file_err(p, "already exists; pass --force to replace it"));
    }
    phasebench_dataset::fsutil::create_dir_all(dir).map_err(|e| file_err(dir, e))
}

/// Writes `text` to `path` atomically (a temporary name, then renamed).
pub(super) fn write_text(path: &Path, text: &str) -> Result<(), LeaderboardError> {
    phasebench_dataset::fsutil::write_atomic(path, text.as_bytes()).map_err(|e| file_err(path, e))
}
