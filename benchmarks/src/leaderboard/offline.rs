//! Offline tables: one per (task, split, dataset) of offline reports (`phasebench eval offline`), a row
//! per embedder; the reference-sequence 1-NN accuracy, Kendall's tau and the value-order
//! correlation, each with a bootstrap interval over query episodes (their pairs share episodes,
//! so the episode is the unit resampled). Reports before format 4 carry no per-episode 1-NN
//! values: their accuracy's interval resamples the query/reference pairs stratified by true
//! phase, as if the pairs were independent (narrower than the episodes' spread says; issue
//! #21); reports before format 3 carry no per-episode tau and VOC and get no interval for them.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use phasebench_dataset::Task;
use phasebench_eval::offline::OfflineReport;

use super::bootstrap::{Units, interval_seed, pooled_mean, stratified_bootstrap};
use super::provenance::KnownRuns;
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

/// Per query episode: the mean of `per_episode` over the views that have a defined value (the
/// column's point value is their mean), or `None` when the report has no per-episode values
/// (format 2) or its views list different episode counts.
#[expect(clippy::cast_precision_loss, reason = "view counts far below 2^52")]
pub(super) fn episode_means(per_view: &[&[f64]]) -> Option<Vec<f64>> {
    let n = per_view.first()?.len();
    if n == 0 || per_view.iter().any(|v| v.len() != n) {
        return None;
    }
    let values: Vec<f64> = (0..n)
        .map(|i| per_view.iter().map(|v| v[i]).sum::<f64>() / per_view.len() as f64)
        .collect();
    values.iter().all(|v| v.is_finite()).then_some(values)
}

/// One embedder's row of an offline table, and its 1-NN accuracy per query episode (format 4
/// on): what its paired difference to rank 1 resamples.
fn offline_row(
    path: &Path,
    r: &OfflineReport,
    runs: &KnownRuns,
    options: Options,
) -> (Row, Option<Units>) {
    let name = &r.embedder.name;
    let point = |value: f64| Estimate {
        value,
        ci_low: None,
        ci_high: None,
        at: None,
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
    let with_interval = |value: f64, episodes: Option<Vec<f64>>, metric: &str| {
        let interval = episodes.map(|e| {
            let seed = interval_seed(
                options.seed,
                &["offline", r.task.as_str(), &r.split, name, metric],
            );
            stratified_bootstrap(&[e], &pooled_mean, options, seed)
        });
        Estimate {
            ci_low: interval.map(|i| i.0),
            ci_high: interval.map(|i| i.1),
            ..point(value)
        }
    };
    let per_episode = &r.reference_sequence.accuracy_per_episode;
    let accuracy = if per_episode.is_empty() {
        // Before format 4: the pairs, stratified by true phase.
        let seed = interval_seed(options.seed, &["offline", r.task.as_str(), &r.split, name]);
        let (lo, hi) = stratified_bootstrap(&hit_strata(r), &pooled_mean, options, seed);
        Estimate {
            ci_low: Some(lo),
            ci_high: Some(hi),
            ..point(r.reference_sequence.accuracy)
        }
    } else {
        with_interval(
            r.reference_sequence.accuracy,
            episode_means(&[per_episode.as_slice()]),
            "accuracy",
        )
    };
    let tau_views: Vec<&[f64]> = r
        .alignment
        .iter()
        .filter(|a| a.kendall_tau.is_finite())
        .map(|a| a.tau_per_episode.as_slice())
        .collect();
    let tau = with_interval(tau, episode_means(&tau_views), "kendall_tau");
    let voc = with_interval(
        r.value_order.voc,
        episode_means(&[r.value_order.voc_per_episode.as_slice()]),
        "voc",
    );
    let info = runs.run_info(r.embedder.checkpoint_sha256.as_deref());
    let units = (!per_episode.is_empty()).then(|| {
        (0u64..)
            .zip(per_episode)
            .map(|(i, &v)| ((0, i), v))
            .collect()
    });
    let row = Row {
        rank: 0,
        embedder: EmbedderId {
            spec: name.clone(),
            kind: r.embedder.kind(),
            checkpoint_sha256: r.embedder.checkpoint_sha256.clone(),
            weights_sha256: r.embedder.weights_sha256.clone(),
            variant: info.variant,
            training_data: info.training_data,
        },
        trials: r.reference_sequence.pairs,
        values: vec![accuracy, tau, voc],
        sources: vec![path.display().to_string()],
        rerun: None,
        versus_first: None,
    };
    (row, units)
}

/// One table per (task, split, dataset) of `reports`: reports on differently named datasets (or
/// another number of episodes) go to tables of their own, whose ids name the dataset when a
/// (task, split) has several; reports that name one dataset but scored different files
/// (differing content digests) are refused.
pub fn offline_tables(
    reports: &[(PathBuf, OfflineReport)],
    runs: &KnownRuns,
    options: Options,
) -> Result<Vec<Table>, LeaderboardError> {
    type Key<'a> = (Task, &'a str, &'a str, usize);
    let mut groups: BTreeMap<Key<'_>, Vec<&(PathBuf, OfflineReport)>> = BTreeMap::new();
    for entry in reports {
        let r = &entry.1;
        groups
            .entry((r.task, r.split.as_str(), r.dataset.as_str(), r.episodes))
            .or_default()
            .push(entry);
    }
    let mut datasets_per_split: BTreeMap<(Task, &str), usize> = BTreeMap::new();
    for &(task, split, _, _) in groups.keys() {
        *datasets_per_split.entry((task, split)).or_default() += 1;
    }
    let metrics = vec![
        metric("ref_nn_accuracy", "reference-sequence 1-NN accuracy", true),
        metric("kendall_tau", "Kendall's tau", true),
        metric("voc", "value-order correlation", true),
    ];
    let mut tables = Vec::new();
    for ((task, split, dataset, episodes), reports) in groups {
        let (p0, r0) = &reports[0];
        let mut rows = Vec::new();
        for (path, r) in reports.iter().map(|e| (&e.0, &e.1)) {
            if let (Some(a), Some(b)) = (&r.dataset_sha256, &r0.dataset_sha256)
                && a != b
            {
                let side = |p: &Path, r: &OfflineReport, digest: &str| {
                    format!(
                        "{} ({}, {} episodes, content {})",
                        p.display(),
                        r.dataset,
                        r.episodes,
                        digest.chars().take(12).collect::<String>()
                    )
                };
                return Err(LeaderboardError::Mixed {
                    what: format!(
                        "offline reports on one dataset name with different contents ({task}, split {split})"
                    ),
                    a: side(p0, r0, b),
                    b: side(path, r, a),
                });
            }
            rows.push(offline_row(path, r, runs, options));
        }
        let id = if datasets_per_split[&(task, split)] > 1 {
            format!("offline-{task}-{split}-{}-{episodes}", id_part(dataset))
        } else {
            format!("offline-{task}-{split}")
        };
        let rows = rank(rows, true, &id, options);
        tables.push(Table {
            id,
            kind: "offline".into(),
            task: task.as_str().into(),
            suite_version: None,
            suite_sha256: None,
            tasks_per_goal: None,
            dataset: Some(dataset.to_string()),
            split: Some(split.to_string()),
            metrics: metrics.clone(),
            rows,
        });
    }
    Ok(tables)
}

/// A dataset name as part of a table id: lowercase ASCII letters, digits, `.` and `-` (a
/// report's dataset name is the submitter's text).
fn id_part(name: &str) -> String {
    name.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A committed format-3 report and the options both tests bootstrap with.
    fn committed() -> (OfflineReport, Options) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/fixtures/results/offline/counting-v3-pixels-format-1.json");
        let report = OfflineReport::from_json(&std::fs::read_to_string(path).unwrap()).unwrap();
        let options = Options {
            resamples: 400,
            ..Options::default()
        };
        (report, options)
    }

    #[test]
    fn the_1nn_accuracy_gets_an_interval_over_query_episodes() {
        let (old, options) = committed();
        let mut r = old.clone();
        let acc = r.reference_sequence.accuracy;
        r.reference_sequence.accuracy_per_episode = (0..r.episodes)
            .map(|i| acc + if i % 2 == 0 { 0.1 } else { -0.1 })
            .collect();
        let accuracy = offline_row(Path::new("new.json"), &r, &KnownRuns::default(), options)
            .0
            .values[0]
            .clone();
        // As wide as episodes that differ by 0.2 say (sd 0.1 over 80 of them), several times
        // the interval of the pairs (a format-3 report), which treats them as independent.
        let width = |e: &Estimate| e.ci_high.unwrap() - e.ci_low.unwrap();
        let pairs = offline_row(Path::new("old.json"), &old, &KnownRuns::default(), options)
            .0
            .values[0]
            .clone();
        #[expect(clippy::cast_precision_loss, reason = "a split's episode count")]
        let expected = 2.0 * 1.96 * 0.1 / (r.episodes as f64).sqrt();
        assert!(
            (width(&accuracy) - expected).abs() < 0.3 * expected,
            "{accuracy:?}: expected a width near {expected}"
        );
        assert!(
            width(&accuracy) > 2.0 * width(&pairs),
            "{accuracy:?} {pairs:?}"
        );
        assert!(accuracy.ci_low.unwrap() < acc && acc < accuracy.ci_high.unwrap());
    }

    #[test]
    fn rows_get_their_difference_to_rank_1_paired_on_episodes() {
        let (old, options) = committed();
        // Two embedders whose episodes spread from 0.1 to 0.5 and that differ by 0.02 on every
        // one of them: each row's own interval is wide, their difference is certain.
        let report = |name: &str, shift: f64| {
            let mut r = old.clone();
            r.embedder.name = name.into();
            r.reference_sequence.accuracy_per_episode = (0..r.episodes)
                .map(|i| 0.1 + 0.4 * f64::from(u8::try_from(i % 5).unwrap()) / 4.0 + shift)
                .collect();
            r.reference_sequence.accuracy =
                pooled_mean(&[r.reference_sequence.accuracy_per_episode.clone()]);
            r
        };
        let mut pairs_only = old.clone();
        pairs_only.embedder.name = "format-3".into();
        pairs_only.reference_sequence.accuracy = 0.2;
        let reports = vec![
            (PathBuf::from("b.json"), report("b", 0.0)),
            (PathBuf::from("a.json"), report("a", 0.02)),
            (PathBuf::from("old.json"), pairs_only),
        ];
        let tables = offline_tables(&reports, &KnownRuns::default(), options).unwrap();
        let rows = &tables[0].rows;
        let names: Vec<&str> = rows.iter().map(|r| r.embedder.spec.as_str()).collect();
        assert_eq!(names, ["a", "b", "format-3"]);
        assert_eq!(
            rows[0].versus_first, None,
            "rank 1 has no difference to itself"
        );
        let d = rows[1].versus_first.clone().expect("both format 4");
        assert!((d.value + 0.02).abs() < 1e-9, "{d:?}");
        assert!(
            (d.ci_high.unwrap() - d.ci_low.unwrap()).abs() < 1e-9,
            "{d:?}"
        );
        let own = &rows[1].values[0];
        assert!(own.ci_high.unwrap() - own.ci_low.unwrap() > 0.04, "{own:?}");
        assert_eq!(rows[2].versus_first, None, "no per-episode values to pair");
    }

    #[test]
    fn tau_and_voc_get_intervals_over_episodes_and_other_data_is_refused() {
        // A report from before format 3: its tau and VOC as reported, without an interval.
        let (old, options) = committed();
        let (row, _) = offline_row(Path::new("old.json"), &old, &KnownRuns::default(), options);
        assert!(row.values[1].ci_low.is_none() && row.values[2].ci_low.is_none());
        assert!(
            row.values[0].ci_low.is_some(),
            "1-NN always has its interval"
        );

        // Per-episode values whose means are the reported ones: intervals around them, wider
        // for the noisier metric, and the same interval twice (seeded).
        let mut r = old.clone();
        let n = r.episodes;
        for a in &mut r.alignment {
            let t = a.kendall_tau;
            a.tau_per_episode = (0..n)
                .map(|i| t + if i % 2 == 0 { 0.01 } else { -0.01 })
                .collect();
        }
        let v = r.value_order.voc;
        r.value_order.voc_per_episode = (0..n)
            .map(|i| v + if i % 2 == 0 { 0.2 } else { -0.2 })
            .collect();
        let (row, _) = offline_row(Path::new("new.json"), &r, &KnownRuns::default(), options);
        let (tau, voc) = (&row.values[1], &row.values[2]);
        let width = |e: &Estimate| e.ci_high.unwrap() - e.ci_low.unwrap();
        for e in [tau, voc] {
            let (lo, hi) = (e.ci_low.unwrap(), e.ci_high.unwrap());
            assert!(lo < e.value && e.value < hi, "{e:?}");
        }
        assert!(width(voc) > 5.0 * width(tau), "{tau:?} {voc:?}");
        assert_eq!(
            offline_row(Path::new("new.json"), &r, &KnownRuns::default(), options)
                .0
                .values,
            row.values
        );
        // Views that disagree on their episodes: no interval rather than a wrong one.
        let mut odd = r.clone();
        odd.alignment[0].tau_per_episode.pop();
        assert!(
            offline_row(Path::new("odd.json"), &odd, &KnownRuns::default(), options)
                .0
                .values[1]
                .ci_low
                .is_none()
        );

        // Two reports that name one dataset but scored different files are not one table.
        let mut a = r.clone();
        a.dataset_sha256 = Some("a".repeat(64));
        let mut b = r.clone();
        b.dataset_sha256 = Some("b".repeat(64));
        b.embedder.name = "other".into();
        let e = offline_tables(
            &[
                (PathBuf::from("a.json"), a.clone()),
                (PathBuf::from("b.json"), b),
            ],
            &KnownRuns::default(),
            options,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("content aaaaaaaaaaaa") && e.contains("content bbbbbbbbbbbb"),
            "{e}"
        );
        // A report without a digest (before format 3) still joins by name and episodes.
        let tables = offline_tables(
            &[
                (PathBuf::from("a.json"), a),
                (PathBuf::from("old.json"), old),
            ],
            &KnownRuns::default(),
            options,
        )
        .unwrap();
        assert_eq!(tables[0].rows.len(), 2);
        assert_eq!(tables[0].id, "offline-counting-test");
        // Another dataset (another name, or another number of episodes): a table of its own,
        // each id naming its dataset.
        let mut c = r.clone();
        c.dataset = "phasebench-counting-96px 0.1.0".into();
        c.dataset_sha256 = Some("c".repeat(64));
        let tables = offline_tables(
            &[
                (PathBuf::from("r.json"), r.clone()),
                (PathBuf::from("c.json"), c),
            ],
            &KnownRuns::default(),
            options,
        )
        .unwrap();
        let ids: Vec<&str> = tables.iter().map(|t| t.id.as_str()).collect();
        assert_eq!(tables.len(), 2, "{ids:?}");
        assert!(
            ids.contains(
                &format!(
                    "offline-counting-test-phasebench-counting-96px-0.1.0-{}",
                    r.episodes
                )
                .as_str()
            ),
            "{ids:?}"
        );
        assert!(tables.iter().all(|t| t.rows.len() == 1));
    }
}
