//! Paired comparisons across suites (`phasebench leaderboard compare`): the same embedder, or
//! two embedders, on two suites whose trials are the same worlds, goals, initial counts and
//! reference episodes and which differ only in the protocol (a reference averaged over
//! demonstrations, several looks per decision). A leaderboard table pairs rows within one suite
//! ([`super::Row::versus_first`]); this pairs them across suites, with the same bootstrap
//! (`bootstrap::paired_difference`: the trials resampled within their goals, each trial's two
//! outcomes kept together).

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use super::bootstrap::{self, Units};
use super::{Estimate, LeaderboardError, Options, fmt_value};
use crate::results::TrialRow;
use crate::suite::{Selection, Suite};

/// One side of a comparison: one embedder's trials on one suite.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Side {
    /// Suite id.
    pub suite_id: String,
    /// Embedder spec.
    pub embedder: String,
    /// The result file(s) the trials came from.
    pub sources: Vec<String>,
}

/// One metric on both sides, and their paired difference `new - base`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PairedMetric {
    /// Column name (`success_rate`, `mean_abs_error`, ...).
    pub name: String,
    /// Whether higher is better.
    pub higher_is_better: bool,
    /// The base side's mean over the trials.
    pub base: f64,
    /// The new side's.
    pub new: f64,
    /// `new - base` per trial, averaged, with its paired bootstrap interval (`None` for the
    /// worst goal, a maximum over goals rather than a mean over trials).
    pub difference: Option<Estimate>,
}

/// A paired comparison of two sides on the same trials.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Comparison {
    /// The side compared against.
    pub base: Side,
    /// The side compared.
    pub new: Side,
    /// Trials on each side.
    pub trials: usize,
    /// Counting: exact success, mean |error|, worst goal's mean |error|; pouring: within one
    /// pour, mean |error| (particles), in % of full, worst level's mean |error|.
    pub metrics: Vec<PairedMetric>,
}

/// A trial's value of one metric.
type Value<'a> = &'a dyn Fn(&TrialRow) -> f64;

fn side(rows: &[TrialRow], which: &str) -> Result<Side, LeaderboardError> {
    let first = rows.first().ok_or_else(|| {
        LeaderboardError::Incomplete(format!("the {which} side holds no closed-loop trials"))
    })?;
    for r in rows {
        for (what, a, b) in [
            ("suites", &first.suite_id, &r.suite_id),
            ("embedders", &first.embedder, &r.embedder),
        ] {
            if a != b {
                return Err(LeaderboardError::Mixed {
                    what: format!("{what} on the {which} side of a comparison"),
                    a: format!("{} ({a})", first.source),
                    b: format!("{} ({b})", r.source),
                });
            }
        }
    }
    Ok(Side {
        suite_id: first.suite_id.clone(),
        embedder: first.embedder.clone(),
        sources: rows
            .iter()
            .map(|r| r.source.clone())
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect(),
    })
}

fn units(rows: &[TrialRow], value: impl Fn(&TrialRow) -> f64) -> Units {
    rows.iter()
        .map(|t| ((u64::from(t.goal_phase), t.trial), value(t)))
        .collect()
}

/// The mean over every trial of `units`.
fn mean(units: &Units) -> f64 {
    bootstrap::pooled_mean(&bootstrap::strata_of(units))
}

/// The largest per-goal mean of `units` (a goal: the first part of a unit's key).
fn worst_goal(units: &Units) -> f64 {
    bootstrap::worst_stratum(&bootstrap::strata_of(units)).1
}

/// Pairs `new` against `base`: each one embedder's trials on one built-in suite, the two suites'
/// trial lists equal and both sides holding the same trials. Refused, naming the files: a side
/// that mixes suites or embedders, suites of other tasks or other trials, sides on different
/// trials.
pub fn compare(
    base: &[TrialRow],
    new: &[TrialRow],
    options: Options,
) -> Result<Comparison, LeaderboardError> {
    let (b, n) = (side(base, "base")?, side(new, "new")?);
    let trials_of = |s: &Side| {
        let suite = Suite::load(&s.suite_id).map_err(|e| LeaderboardError::File {
            path: s.sources.join(", "),
            message: e.to_string(),
        })?;
        let trials = suite
            .trials(Selection::default())
            .map_err(|e| LeaderboardError::File {
                path: s.sources.join(", "),
                message: e.to_string(),
            })?;
        // The world version too: suites of one seed on two world versions share their trial
        // list but not their worlds (counting-v2 and counting-v3).
        Ok::<_, LeaderboardError>((suite.spec.task, suite.world_version(), trials))
    };
    if trials_of(&b)? != trials_of(&n)? {
        return Err(LeaderboardError::Mixed {
            what: "suites whose trials differ (other worlds, world versions, goals, starts or references)"
                .into(),
            a: format!("{} ({})", b.sources.join(", "), b.suite_id),
            b: format!("{} ({})", n.sources.join(", "), n.suite_id),
        });
    }
    let keys = |rows: &[TrialRow]| -> BTreeSet<(u32, u64)> {
        rows.iter().map(|t| (t.goal_phase, t.trial)).collect()
    };
    if keys(base) != keys(new) || keys(base).len() != base.len() || keys(new).len() != new.len() {
        return Err(LeaderboardError::Incomplete(format!(
            "{} ({} trials) and {} ({} trials) do not hold the same trials once each: run both on one selection",
            b.sources.join(", "),
            base.len(),
            n.sources.join(", "),
            new.len()
        )));
    }
    let counting = base[0].task == "counting";
    let success = |t: &TrialRow| f64::from(u8::from(t.success));
    let abs = |t: &TrialRow| f64::from(t.error.unsigned_abs());
    let percent = |t: &TrialRow| t.error_percent.unwrap_or(f64::NAN).abs();
    let mut columns: Vec<(&str, bool, Value<'_>)> = vec![
        ("success_rate", true, &success),
        ("mean_abs_error", false, &abs),
    ];
    if !counting {
        columns.push(("mean_abs_error_percent", false, &percent));
    }
    let mut metrics: Vec<PairedMetric> = columns
        .into_iter()
        .map(|(name, higher_is_better, value)| {
            let (ub, un) = (units(base, value), units(new, value));
            let seed = bootstrap::interval_seed(
                options.seed,
                &[
                    "compare",
                    &b.suite_id,
                    &b.embedder,
                    &n.suite_id,
                    &n.embedder,
                    name,
                ],
            );
            PairedMetric {
                name: name.into(),
                higher_is_better,
                base: mean(&ub),
                new: mean(&un),
                difference: bootstrap::paired_difference(&un, &ub, options, seed),
            }
        })
        .collect();
    let (ub, un) = (units(base, abs), units(new, abs));
    metrics.push(PairedMetric {
        name: "worst_goal_abs_error".into(),
        higher_is_better: false,
        base: worst_goal(&ub),
        new: worst_goal(&un),
        difference: None,
    });
    Ok(Comparison {
        base: b,
        new: n,
        trials: base.len(),
        metrics,
    })
}

/// The Markdown tables of `comparisons`, one per set of columns (a task), in order of first
/// appearance: one row each, every metric as `base -> new` and, where it is a mean over trials,
/// the paired difference with its interval.
pub fn to_markdown(comparisons: &[Comparison]) -> String {
    let columns =
        |c: &Comparison| -> Vec<String> { c.metrics.iter().map(|m| m.name.clone()).collect() };
    let mut groups: Vec<(Vec<String>, Vec<&Comparison>)> = Vec::new();
    for c in comparisons {
        match groups.iter_mut().find(|(names, _)| *names == columns(c)) {
            Some((_, members)) => members.push(c),
            None => groups.push((columns(c), vec![c])),
        }
    }
    let mut s = String::new();
    for (_, members) in groups {
        if !s.is_empty() {
            s += "\n";
        }
        s += "| base | new | trials |";
        let mut rule = String::from("|---|---|---|");
        for m in &members[0].metrics {
            s += &format!(" {} |", m.name);
            rule += "---|";
            if m.difference.is_some() {
                s += " paired difference [95 %] |";
                rule += "---|";
            }
        }
        s += &format!("\n{rule}\n");
        for c in members {
            s += &format!(
                "| {} on {} | {} on {} | {} |",
                c.base.embedder, c.base.suite_id, c.new.embedder, c.new.suite_id, c.trials
            );
            for m in &c.metrics {
                s += &format!(" {} -> {} |", fmt_value(m.base), fmt_value(m.new));
                if let Some(d) = &m.difference {
                    s += &format!(
                        " {} [{}, {}] |",
                        signed(d.value),
                        signed(d.ci_low.unwrap_or(f64::NAN)),
                        signed(d.ci_high.unwrap_or(f64::NAN))
                    );
                }
            }
            s += "\n";
        }
    }
    s
}

/// A difference with its sign, to the digits [`fmt_value`] gives its magnitude.
fn signed(v: f64) -> String {
    if v.is_finite() && v >= 0.0 {
        format!("+{}", fmt_value(v))
    } else {
        fmt_value(v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(suite: &str, embedder: &str, trial: u64, goal_phase: u32, error: i32) -> TrialRow {
        TrialRow {
            suite_id: suite.into(),
            suite_version: 1,
            suite_sha256: String::new(),
            task: "counting".into(),
            reduced: false,
            tasks_per_goal: 50,
            trial,
            goal_phase,
            goal_count: 15 - goal_phase,
            error,
            error_percent: None,
            success: error == 0,
            embedder: embedder.into(),
            embedder_kind: "tcn".into(),
            checkpoint_sha256: None,
            weights_sha256: None,
            distance_to_goal: Vec::new(),
            source: format!("{suite}-{embedder}/results.parquet"),
        }
    }

    #[test]
    fn pairs_the_same_trials_across_suites_and_refuses_others() {
        // Goal 15 (trials 0, 1) and goal 14 (trials 50, 51): the new side fixes two misses.
        let errors_base = [(0, 15, 1), (1, 15, 0), (50, 14, -2), (51, 14, 1)];
        let base: Vec<TrialRow> = errors_base
            .iter()
            .map(|&(t, g, e)| row("counting-96-v1", "tcn:m", t, g, e))
            .collect();
        let new: Vec<TrialRow> = [(0, 15, 0), (1, 15, 0), (50, 14, 0), (51, 14, 1)]
            .iter()
            .map(|&(t, g, e)| row("counting-96-mean-v1", "tcn:m", t, g, e))
            .collect();
        let options = Options {
            resamples: 200,
            ..Options::default()
        };
        let c = compare(&base, &new, options).unwrap();
        assert_eq!(c.trials, 4);
        let names: Vec<&str> = c.metrics.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            ["success_rate", "mean_abs_error", "worst_goal_abs_error"]
        );
        let (s, e, w) = (&c.metrics[0], &c.metrics[1], &c.metrics[2]);
        assert_eq!((s.base, s.new), (0.25, 0.75));
        let d = s.difference.as_ref().unwrap();
        assert!((d.value - 0.5).abs() < 1e-12);
        assert!(d.ci_low.unwrap() <= 0.5 && d.ci_high.unwrap() >= 0.5);
        assert_eq!((e.base, e.new), (1.0, 0.25));
        assert!((e.difference.as_ref().unwrap().value + 0.75).abs() < 1e-12);
        // Goal 14's mean |error| 1.5 -> 0.5; goal 15's 0.5 -> 0.
        assert_eq!((w.base, w.new, w.difference.is_none()), (1.5, 0.5, true));
        let md = to_markdown(&[c]);
        assert!(
            md.contains("| tcn:m on counting-96-v1 | tcn:m on counting-96-mean-v1 | 4 |"),
            "{md}"
        );
        assert!(md.contains("+0.500 ["), "{md}");
        // A suite of other trials (the held-out appearance) is refused, naming both files.
        let other: Vec<TrialRow> = new
            .iter()
            .map(|r| TrialRow {
                suite_id: "counting-ood-v3".into(),
                source: "other/results.parquet".into(),
                ..r.clone()
            })
            .collect();
        let err = compare(&base, &other, options).unwrap_err().to_string();
        assert!(
            err.contains("trials differ") && err.contains("other/results.parquet"),
            "{err}"
        );
        // Sides on different trials, and a side mixing embedders, are refused.
        let err = compare(&base, &new[..3], options).unwrap_err().to_string();
        assert!(err.contains("3 trials"), "{err}");
        let mut mixed = new.clone();
        mixed[0].embedder = "pixels".into();
        let err = compare(&base, &mixed, options).unwrap_err().to_string();
        assert!(err.contains("embedders on the new side"), "{err}");
        assert!(compare(&[], &new, options).is_err());
    }

    #[test]
    fn pouring_compares_the_level_in_percent_too_in_a_table_of_its_own() {
        let pour = |suite: &str, trial: u64, error: i32| TrialRow {
            task: "pouring".into(),
            error_percent: Some(f64::from(error) / 3.68),
            success: error.abs() <= 15,
            ..row(suite, "tcn:p", trial, 0, error)
        };
        let base = [pour("pouring-96-v1", 0, 20), pour("pouring-96-v1", 1, -4)];
        let new = [
            pour("pouring-96-mean-v1", 0, 10),
            pour("pouring-96-mean-v1", 1, -4),
        ];
        let options = Options {
            resamples: 100,
            ..Options::default()
        };
        let p = compare(&base, &new, options).unwrap();
        let names: Vec<&str> = p.metrics.iter().map(|m| m.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "success_rate",
                "mean_abs_error",
                "mean_abs_error_percent",
                "worst_goal_abs_error"
            ]
        );
        assert_eq!((p.metrics[0].base, p.metrics[0].new), (0.5, 1.0));
        let d = p.metrics[2].difference.as_ref().unwrap().value;
        assert!((d + 5.0 / 3.68).abs() < 1e-9, "{d}");
        let c = compare(
            &[row("counting-96-v1", "tcn:m", 0, 15, 1)],
            &[row("counting-96-mean-v1", "tcn:m", 0, 15, 0)],
            options,
        )
        .unwrap();
        let md = to_markdown(&[c.clone(), p, c]);
        assert_eq!(md.matches("| base | new | trials |").count(), 2, "{md}");
        assert_eq!(md.matches("mean_abs_error_percent").count(), 1, "{md}");
    }

    #[test]
    fn suites_of_one_trial_list_on_two_world_versions_are_refused() {
        // counting-v2 holds counting-v3's trial list (the same seeds) on world version 2.
        let trials = |id: &str| {
            Suite::load(id)
                .unwrap()
                .trials(Selection::default())
                .unwrap()
        };
        assert_eq!(trials("counting-v2"), trials("counting-v3"));
        let [v2, v3] =
            ["counting-v2", "counting-v3"].map(|suite| vec![row(suite, "tcn:m", 0, 15, 0)]);
        let err = compare(&v2, &v3, Options::default())
            .unwrap_err()
            .to_string();
        assert!(err.contains("world versions"), "{err}");
        // The same worlds at another image size pair (counting-v3 at 96 px).
        let v3_96 = vec![row("counting-96-v1", "tcn:m", 0, 15, 1)];
        assert!(compare(&v3, &v3_96, Options::default()).is_ok());
    }
}
