//! Closed-loop tables: one per suite family, a row per embedder (and checkpoint), the point
//! estimates from [`super::aggregate`], the intervals from [`super::bootstrap`].

use std::collections::{BTreeMap, BTreeSet};

use super::aggregate::RowKey;
use super::bootstrap::{Units, interval_seed, pooled_mean, stratified_bootstrap, worst_stratum};
use super::{
    EmbedderId, Estimate, LeaderboardError, Metric, Options, RerunMark, ResultSet, Row, Table,
    metric, rank,
};
use crate::results::TrialRow;
use crate::suite::{Selection, Suite};

/// `counting-v2` -> `counting`.
fn family(id: &str) -> &str {
    match id.rsplit_once("-v") {
        Some((base, v)) if !v.is_empty() && v.bytes().all(|b| b.is_ascii_digit()) => base,
        _ => id,
    }
}

fn describe(r: &TrialRow) -> String {
    format!(
        "{} ({} version {}, spec sha256 {}…{})",
        r.source,
        r.suite_id,
        r.suite_version,
        &r.suite_sha256[..r.suite_sha256.len().min(12)],
        if r.reduced {
            format!(", reduced to {} per goal", r.tasks_per_goal)
        } else {
            String::new()
        }
    )
}

/// Checks that rows of one suite family can be ranked together.
fn check_mixing(rows: &[&TrialRow]) -> Result<(), LeaderboardError> {
    let first = rows[0];
    for r in rows {
        let what = if r.suite_id != first.suite_id || r.suite_version != first.suite_version {
            "different suite versions"
        } else if r.suite_sha256 != first.suite_sha256 {
            "different spec files of one suite version"
        } else if r.reduced != first.reduced
            || (r.reduced && r.tasks_per_goal != first.tasks_per_goal)
        {
            "full and reduced runs (or reductions of different sizes)"
        } else {
            continue;
        };
        return Err(LeaderboardError::Mixed {
            what: what.into(),
            a: describe(first),
            b: describe(r),
        });
    }
    Ok(())
}

/// The number of trials the row's selection stands for in the built-in suite it names. A
/// suite this build does not ship, or a spec that is not the shipped one, cannot be checked
/// and is refused.
fn expected_trials(r: &TrialRow) -> Result<usize, LeaderboardError> {
    let (suite, differences) = Suite::shipped_as(&r.suite_id, r.suite_version, &r.suite_sha256)
        .map_err(|e| {
            LeaderboardError::Incomplete(format!(
                "{}: suite {}: {e}; its trials cannot be checked against the suite",
                r.source, r.suite_id
            ))
        })?;
    if !differences.is_empty() {
        return Err(LeaderboardError::Mixed {
            what: "results of another spec than the built-in suite's".into(),
            a: describe(r),
            b: format!(
                "this build's {} (version {}, spec sha256 {}…)",
                r.suite_id,
                suite.spec.version,
                &suite.sha256[..12]
            ),
        });
    }
    let selection = Selection {
        tasks_per_goal: r.reduced.then_some(r.tasks_per_goal),
        ..Selection::default()
    };
    suite
        .trials(selection)
        .map(|t| t.len())
        .map_err(|e| LeaderboardError::Incomplete(format!("{}: {e}", r.source)))
}

/// Checks that `trials` hold every trial of their selection once.
fn check_complete(spec: &str, trials: &[&TrialRow]) -> Result<(), LeaderboardError> {
    let mut seen: BTreeMap<u64, &str> = BTreeMap::new();
    for t in trials {
        if let Some(other) = seen.insert(t.trial, &t.source) {
            return Err(LeaderboardError::Incomplete(format!(
                "trial {} of {} with {spec} appears twice: in {other} and in {}",
                t.trial, t.suite_id, t.source
            )));
        }
    }
    let expected = expected_trials(trials[0])?;
    if expected != trials.len() {
        let sources: BTreeSet<&str> = trials.iter().map(|t| t.source.as_str()).collect();
        return Err(LeaderboardError::Incomplete(format!(
            "{} with {spec}: {} of the selection's {expected} trials in {} (a shard missing?)",
            trials[0].suite_id,
            trials.len(),
            sources.into_iter().collect::<Vec<_>>().join(", ")
        )));
    }
    Ok(())
}

/// The columns of a closed-loop table of `task`.
fn metrics(counting: bool) -> Vec<Metric> {
    if counting {
        vec![
            metric("success_rate", "exact success", true),
            metric("mean_abs_error", "mean |count error|", false),
            metric("worst_goal_abs_error", "worst n_goal: mean |error|", false),
        ]
    } else {
        vec![
            metric("mean_abs_error", "mean |error| (particles)", false),
            metric("mean_abs_error_percent", "mean |error| (% of full)", false),
            metric("success_rate", "within one pour", true),
            metric("worst_goal_abs_error", "worst level: mean |error|", false),
        ]
    }
}

/// One embedder's row of a closed-loop table from its (complete) trials, and its trials'
/// values of the table's first metric (success when counting, |error| when pouring) by
/// (goal phase, trial): what its paired difference to rank 1 resamples.
fn closed_loop_row(
    key: &RowKey,
    trials: &[&TrialRow],
    loaded: &ResultSet,
    options: Options,
    counting: bool,
) -> (Row, Units) {
    let aggregates = &loaded.aggregates;
    let (suite, spec, checkpoint) = key;
    // The bootstrap's strata: the row's trials by goal, in goal-phase order.
    let mut strata: BTreeMap<u32, Vec<&TrialRow>> = BTreeMap::new();
    for t in trials {
        strata.entry(t.goal_phase).or_default().push(t);
    }
    let column = |f: &dyn Fn(&TrialRow) -> f64| -> Vec<Vec<f64>> {
        strata
            .values()
            .map(|v| v.iter().map(|t| f(t)).collect())
            .collect()
    };
    let success_of = |t: &TrialRow| f64::from(u8::from(t.success));
    let abs_of = |t: &TrialRow| f64::from(t.error.unsigned_abs());
    let success = column(&success_of);
    let abs = column(&abs_of);
    let percent = column(&|t| t.error_percent.unwrap_or(f64::NAN).abs());
    // Not the checkpoint's hash: burn's records carry random parameter ids, so a rerun with
    // byte-identical weights has another hash, and should still get the same intervals.
    let seed = |m: &str| interval_seed(options.seed, &[suite, spec, m]);
    let means = aggregates.rows[key];
    let with_interval = |value: f64, strata: &[Vec<f64>], name: &str| {
        let (lo, hi) = stratified_bootstrap(strata, &pooled_mean, options, seed(name));
        Estimate {
            value,
            ci_low: Some(lo),
            ci_high: Some(hi),
            at: None,
        }
    };
    let sr = with_interval(means.success_rate, &success, "success_rate");
    let mae = with_interval(means.mean_abs_error, &abs, "mean_abs_error");
    // The worst goal: the largest per-goal mean |error|; on a tie, the smallest goal count.
    let worst_goal = aggregates
        .goals
        .iter()
        .filter(|g| (&g.suite_id, &g.embedder, &g.checkpoint_sha256) == (suite, spec, checkpoint))
        .max_by(|a, b| {
            a.mean_abs_error
                .total_cmp(&b.mean_abs_error)
                .then(b.goal_count.cmp(&a.goal_count))
        })
        .expect("a row has trials");
    let (lo, hi) = stratified_bootstrap(
        &abs,
        &|s: &[Vec<f64>]| worst_stratum(s).1,
        options,
        seed("worst_goal_abs_error"),
    );
    let worst = Estimate {
        value: worst_goal.mean_abs_error,
        ci_low: Some(lo),
        ci_high: Some(hi),
        at: Some(if counting {
            format!("n_goal {}", worst_goal.goal_count)
        } else {
            format!("{} particles", worst_goal.goal_count)
        }),
    };
    let values = if counting {
        vec![sr, mae, worst]
    } else {
        let p = with_interval(
            means.mean_abs_error_percent,
            &percent,
            "mean_abs_error_percent",
        );
        vec![mae, p, sr, worst]
    };
    let info = loaded.runs.run_info(checkpoint.as_deref());
    let sources: Vec<String> = trials
        .iter()
        .map(|t| t.source.clone())
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    let first_metric: &dyn Fn(&TrialRow) -> f64 = if counting { &success_of } else { &abs_of };
    let units: Units = trials
        .iter()
        .map(|t| ((u64::from(t.goal_phase), t.trial), first_metric(t)))
        .collect();
    let row = Row {
        rank: 0,
        embedder: EmbedderId {
            spec: spec.clone(),
            kind: trials[0].embedder_kind.clone(),
            checkpoint_sha256: checkpoint.clone(),
            weights_sha256: trials[0].weights_sha256.clone(),
            variant: info.variant,
            training_data: info.training_data,
        },
        trials: trials.len(),
        values,
        rerun: RerunMark::of(&sources, &loaded.reruns),
        sources,
        versus_first: None,
    };
    (row, units)
}

/// One table per suite family of `trials`, refusing what must not be ranked together.
pub fn closed_loop_tables(
    loaded: &ResultSet,
    options: Options,
) -> Result<Vec<Table>, LeaderboardError> {
    let trials = &loaded.trials;
    let mut families: BTreeMap<&str, Vec<&TrialRow>> = BTreeMap::new();
    for r in trials {
        families.entry(family(&r.suite_id)).or_default().push(r);
    }
    let mut tables = Vec::new();
    for rows in families.values() {
        check_mixing(rows)?;
        let first = rows[0];
        let counting = first.task == "counting";
        let mut by_embedder: BTreeMap<RowKey, Vec<&TrialRow>> = BTreeMap::new();
        for r in rows {
            by_embedder
                .entry((
                    r.suite_id.clone(),
                    r.embedder.clone(),
                    r.checkpoint_sha256.clone(),
                ))
                .or_default()
                .push(r);
        }
        let metrics = metrics(counting);
        let mut table_rows = Vec::new();
        for (key, trials) in by_embedder {
            check_complete(&key.1, &trials)?;
            let (row, units) = closed_loop_row(&key, &trials, loaded, options, counting);
            table_rows.push((row, Some(units)));
        }
        let table_rows = rank(
            table_rows,
            metrics[0].higher_is_better,
            &first.suite_id,
            options,
        );
        tables.push(Table {
            id: first.suite_id.clone(),
            kind: "closed-loop".into(),
            task: first.task.clone(),
            suite_version: Some(first.suite_version),
            suite_sha256: Some(first.suite_sha256.clone()),
            tasks_per_goal: first.reduced.then_some(first.tasks_per_goal),
            dataset: None,
            split: None,
            metrics,
            rows: table_rows,
        });
    }
    Ok(tables)
}
