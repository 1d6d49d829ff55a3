//! Offline tables: one per (task, split) of offline reports (`phasebench eval offline`), a row
//! per embedder; the reference-sequence 1-NN accuracy with a bootstrap interval over its
//! query/reference pairs stratified by true phase, Kendall's tau and the value-order
//! correlation as reported.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_dataset::Task;
use phasebench_eval::offline::OfflineReport;

use super::bootstrap::{interval_seed, pooled_mean, stratified_bootstrap};
use super::{EmbedderId, Estimate, LeaderboardError, Options, Row, Table, metric, rank};

/// The bootstrap's strata of a report's reference-sequence 1-NN: per true phase, its pairs'
/// hits (1) and misses (0), from the confusion matrix.
fn hit_strata(r: &OfflineReport) -> Vec<Vec<f64>> {
    r.reference_sequence
        .confusion
        .iter()
        .enumerate()
        .map(|(truth, counts)| {
            counts
                .iter()
                .enumerate()
                .flat_map(|(pred, &c)| {
                    std::iter::repeat_n(
                        f64::from(u8::from(pred == truth)),
                        usize::try_from(c).expect("pair counts fit in memory"),
                    )
                })
                .collect::<Vec<f64>>()
        })
        .filter(|v| !v.is_empty())
        .collect()
}

/// One embedder's row of an offline table.
fn offline_row(path: &Path, r: &OfflineReport, options: Options) -> Row {
    let name = &r.embedder.name;
    let seed = interval_seed(options.seed, &["offline", r.task.as_str(), &r.split, name]);
    let (lo, hi) = stratified_bootstrap(&hit_strata(r), &pooled_mean, options, seed);
    let point = |value: f64| Estimate {
        value,
        ci_low: None,
        ci_high: None,
        at: None,
    };
    let accuracy = Estimate {
        ci_low: Some(lo),
        ci_high: Some(hi),
        ..point(r.reference_sequence.accuracy)
    };
    // Views where tau is undefined (too few pairs) do not count.
    let taus: Vec<f64> = r
        .alignment
        .iter()
        .map(|a| a.kendall_tau)
        .filter(|t| t.is_finite())
        .collect();
    let tau = if taus.is_empty() {
        f64::NAN
    } else {
        pooled_mean(&[taus])
    };
    let info = super::provenance::run_info(name, r.embedder.checkpoint_sha256.as_deref());
    Row {
        rank: 0,
        embedder: EmbedderId {
            spec: name.clone(),
            kind: r.embedder.kind(),
            checkpoint_sha256: r.embedder.checkpoint_sha256.clone(),
            variant: info.variant,
            training_data: info.training_data,
        },
        trials: r.reference_sequence.pairs,
        values: vec![accuracy, point(tau), point(r.value_order.voc)],
        sources: vec![path.display().to_string()],
    }
}

/// One table per (task, split) of `reports`, refusing reports on different datasets in one.
pub fn offline_tables(
    reports: &[(PathBuf, OfflineReport)],
    options: Options,
) -> Result<Vec<Table>, LeaderboardError> {
    let mut groups: BTreeMap<(Task, &str), Vec<&(PathBuf, OfflineReport)>> = BTreeMap::new();
    for entry in reports {
        groups
            .entry((entry.1.task, entry.1.split.as_str()))
            .or_default()
            .push(entry);
    }
    let metrics = vec![
        metric("ref_nn_accuracy", "reference-sequence 1-NN accuracy", true),
        metric("kendall_tau", "Kendall's tau", true),
        metric("voc", "value-order correlation", true),
    ];
    let mut tables = Vec::new();
    for ((task, split), reports) in groups {
        let (p0, r0) = &reports[0];
        let mut rows = Vec::new();
        for (path, r) in reports.iter().map(|e| (&e.0, &e.1)) {
            if r.dataset != r0.dataset || r.episodes != r0.episodes {
                let side = |p: &Path, r: &OfflineReport| {
                    format!("{} ({}, {} episodes)", p.display(), r.dataset, r.episodes)
                };
                return Err(LeaderboardError::Mixed {
                    what: format!("offline reports on different datasets ({task}, split {split})"),
                    a: side(p0, r0),
                    b: side(path, r),
                });
            }
            rows.push(offline_row(path, r, options));
        }
        rank(&mut rows, true);
        tables.push(Table {
            id: format!("offline-{task}-{split}"),
            kind: "offline".into(),
            task: task.as_str().into(),
            suite_version: None,
            suite_sha256: None,
            tasks_per_goal: None,
            dataset: Some(r0.dataset.clone()),
            split: Some(split.to_string()),
            metrics: metrics.clone(),
            rows,
        });
    }
    Ok(tables)
}
