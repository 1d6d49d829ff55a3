//! The paper's figures and the comparisons it left open, built from result files, offline
//! reports and training metrics (never from numbers typed in).
//!
//! | name | from | shows |
//! |---|---|---|
//! | `count-error` | a counting suite's trials | n_final - n_goal vs n_goal, mean ± std per embedder (the paper's counting figure) |
//! | `pouring-error` | `pouring-v2` trials | error in particles vs desired fullness, mean ± 2σ (the paper's pouring figure) |
//! | `pouring-tilted` | `pouring-tilted-v2` trials | the same with the camera rolled (the paper's tilted monitor) |
//! | `distance-to-go` | closed-loop trials and offline reports | embedding distance to the goal frame along rollouts (relative to the first step) and along reference sequences (relative to the largest), mean ± 2σ |
//! | `learning-curves` | `metrics.csv` of training runs | validation reference-sequence 1-NN accuracy and loss per run (sampler comparison) |
//! | `confusion` | offline reports | the reference-sequence 1-NN confusion matrix per embedder (rows: true phase, shares) |
//! | `phase-accuracy` | offline reports | per task, reference-sequence 1-NN accuracy and mean \|dphase\| by true phase, one line per report (where along the task an embedder fails) |
//! | `embedders` | the leaderboard | each table's headline metric per embedder, with its interval |

use std::collections::BTreeMap;
use std::path::Path;

use phasebench_benchmarks::leaderboard::{GoalStats, Leaderboard};
use phasebench_benchmarks::results::TrialRow;
use phasebench_benchmarks::run::mean_std;
use phasebench_eval::offline::OfflineReport;
use phasebench_train::metrics::PhaseStats;

use crate::SiteError;
use crate::plot::{Chart, Figure, Panel, Series};

/// Every figure's name, in the order the site shows them.
pub const NAMES: [&str; 8] = [
    "count-error",
    "pouring-error",
    "pouring-tilted",
    "distance-to-go",
    "learning-curves",
    "confusion",
    "phase-accuracy",
    "embedders",
];

/// A training run's per-epoch validation metrics (`metrics.csv`).
#[derive(Debug, Clone, PartialEq)]
pub struct Curve {
    /// Legend label (the run's name).
    pub label: String,
    /// `(steps, val_ref_accuracy, val_loss)` per evaluated epoch.
    pub points: Vec<(f64, f64, f64)>,
}

impl Curve {
    /// Reads a `metrics.csv` with training's reader
    /// ([`phasebench_train::training::read_metrics_file`]): the reference-sequence accuracy, or
    /// the cross-episode 1-NN accuracy for runs without a robot view (or from before the
    /// column).
    pub fn read(path: &Path, label: &str) -> Result<Self, SiteError> {
        let rows = phasebench_train::training::read_metrics_file(path)?;
        let reference = rows.iter().any(|r| !r.val_ref_accuracy.is_nan());
        let points = rows
            .iter()
            .map(|r| {
                let accuracy = if reference {
                    r.val_ref_accuracy
                } else {
                    r.val_nn_accuracy
                };
                #[expect(clippy::cast_precision_loss, reason = "step counts far below 2^52")]
                (r.steps as f64, accuracy, r.val_loss)
            })
            .collect();
        Ok(Self {
            label: label.to_string(),
            points,
        })
    }
}

/// What figures are drawn from.
#[derive(Debug, Default)]
pub struct Inputs<'a> {
    /// Closed-loop trials.
    pub trials: &'a [TrialRow],
    /// Their per-goal statistics (the leaderboard's aggregation).
    pub goals: &'a [GoalStats],
    /// Offline reports.
    pub offline: &'a [(std::path::PathBuf, OfflineReport)],
    /// Training curves.
    pub curves: &'a [Curve],
    /// The leaderboard of the same results.
    pub leaderboard: Option<&'a Leaderboard>,
}

/// Trials of one suite, by embedder (sorted).
fn by_embedder<'a>(trials: &'a [TrialRow], suite: &str) -> BTreeMap<&'a str, Vec<&'a TrialRow>> {
    let mut m: BTreeMap<&str, Vec<&TrialRow>> = BTreeMap::new();
    for t in trials.iter().filter(|t| t.suite_id == suite) {
        m.entry(t.embedder.as_str()).or_default().push(t);
    }
    m
}

/// Error vs goal per embedder (and checkpoint): `(goal x, mean error, sigmas * std)`.
fn error_series(
    goals: &[GoalStats],
    suite: &str,
    x: &dyn Fn(u32) -> f64,
    sigmas: f64,
) -> Vec<Series> {
    let mut rows: BTreeMap<&str, Vec<&GoalStats>> = BTreeMap::new();
    for g in goals.iter().filter(|g| g.suite_id == suite) {
        rows.entry(g.embedder.as_str()).or_default().push(g);
    }
    rows.into_iter()
        .map(|(name, goals)| Series {
            label: name.to_string(),
            points: goals
                .iter()
                .map(|g| (x(g.goal_count), g.mean_error, sigmas * g.std_error))
                .collect(),
        })
        .collect()
}

fn figure(name: &str, panels: Vec<Panel>, columns: usize) -> Option<Figure> {
    (!panels.is_empty()).then(|| Figure {
        name: name.to_string(),
        panels,
        columns,
        panel_size: (620, 440),
    })
}

/// The figure `name` from `inputs`, or `None` when the inputs hold nothing it needs.
pub fn build(name: &str, inputs: &Inputs<'_>) -> Option<Figure> {
    match name {
        "count-error" => count_error(inputs),
        "pouring-error" => pouring(inputs, false),
        "pouring-tilted" => pouring(inputs, true),
        "distance-to-go" => distance_to_go(inputs),
        "learning-curves" => learning_curves(inputs),
        "confusion" => confusion(inputs),
        "phase-accuracy" => phase_accuracy(inputs),
        "embedders" => embedders(inputs),
        _ => None,
    }
}

/// The suites of `task` in the inputs: in-distribution ones before their variants (ood),
/// then by id; tilted pouring suites only with `tilted`, ood ones only with `ood`.
fn of<'a>(inputs: &Inputs<'a>, task: &str, tilted: bool, ood: bool) -> Vec<&'a str> {
    let mut suites: Vec<(&str, &str)> = inputs
        .trials
        .iter()
        .map(|t| (t.task.as_str(), t.suite_id.as_str()))
        .collect();
    suites.sort_unstable_by_key(|(t, s)| (*t, s.contains("ood"), *s));
    suites.dedup();
    suites
        .into_iter()
        .filter(|(t, s)| {
            *t == task && s.contains("tilted") == tilted && (ood || !s.contains("ood"))
        })
        .map(|(_, s)| s)
        .collect()
}

#[expect(clippy::cast_precision_loss, reason = "345 particles")]
fn full(g: u32) -> f64 {
    100.0 * f64::from(g) / phasebench_benchmarks::results::FULL_PARTICLES as f64
}

fn count_error(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "count-error";
    let panels = of(inputs, "counting", false, true)
        .into_iter()
        .map(|suite| Panel {
            title: format!("{suite}: final count error by goal"),
            x_label: "n_goal (objects left in the area)".into(),
            y_label: "n_final - n_goal (mean ± std)".into(),
            chart: Chart::Whiskers {
                series: error_series(inputs.goals, suite, &f64::from, 1.0),
            },
        })
        .collect();
    figure(name, panels, 2)
}

fn pouring(inputs: &Inputs<'_>, tilted: bool) -> Option<Figure> {
    let name = if tilted {
        "pouring-tilted"
    } else {
        "pouring-error"
    };
    let panels = of(inputs, "pouring", tilted, true)
        .into_iter()
        .map(|suite| Panel {
            title: format!("{suite}: pouring error by desired fullness"),
            x_label: "desired fullness (% of full = 345 particles)".into(),
            y_label: "final - goal particles (mean ± 2σ)".into(),
            chart: Chart::Whiskers {
                series: error_series(inputs.goals, suite, &full, 2.0),
            },
        })
        .collect();
    figure(name, panels, 2)
}

fn distance_to_go(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "distance-to-go";
    let mut panels: Vec<Panel> = ["counting", "pouring"]
        .iter()
        .filter_map(|task| of(inputs, task, false, false).first().copied())
        .map(|suite| Panel {
            title: format!("{suite}: distance to the goal frame along rollouts"),
            x_label: "policy step".into(),
            y_label: "distance / first step's (mean ± 2σ)".into(),
            chart: Chart::Bands {
                series: rollout_distance(inputs.trials, suite),
            },
        })
        .collect();
    for task in ["counting", "pouring"] {
        let series: Vec<Series> = inputs
            .offline
            .iter()
            .filter(|(_, r)| r.task.as_str() == task && !r.value_order.distance_mean.is_empty())
            .map(|(_, r)| reference_distance(r))
            .collect();
        if !series.is_empty() {
            panels.push(Panel {
                title: format!("{task}: distance to the last frame along reference sequences"),
                x_label: "phase".into(),
                y_label: "distance / largest (mean ± 2σ)".into(),
                chart: Chart::Bands { series },
            });
        }
    }
    figure(name, panels, 2)
}

fn learning_curves(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "learning-curves";
    if inputs.curves.is_empty() {
        return None;
    }
    let pick = |k: usize| -> Vec<Series> {
        inputs
            .curves
            .iter()
            .map(|c| Series {
                label: c.label.clone(),
                points: c
                    .points
                    .iter()
                    .filter(|p| {
                        if k == 1 {
                            p.1.is_finite()
                        } else {
                            p.2.is_finite()
                        }
                    })
                    .map(|p| (p.0, if k == 1 { p.1 } else { p.2 }, 0.0))
                    .collect(),
            })
            .collect()
    };
    figure(
        name,
        vec![
            Panel {
                title: "validation: reference-sequence 1-NN accuracy".into(),
                x_label: "training steps".into(),
                y_label: "exact-phase accuracy".into(),
                chart: Chart::Bands { series: pick(1) },
            },
            Panel {
                title: "validation: triplet loss".into(),
                x_label: "training steps".into(),
                y_label: "loss".into(),
                chart: Chart::Bands { series: pick(2) },
            },
        ],
        2,
    )
}

fn confusion(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "confusion";
    let panels = inputs
        .offline
        .iter()
        .filter(|(_, r)| !r.reference_sequence.confusion.is_empty())
        .take(8)
        .map(|(_, r)| {
            #[expect(clippy::cast_precision_loss, reason = "pair counts far below 2^52")]
            let cells = r
                .reference_sequence
                .confusion
                .iter()
                .map(|row| {
                    let n = row.iter().sum::<u64>().max(1) as f64;
                    row.iter().map(|&c| c as f64 / n).collect()
                })
                .collect();
            Panel {
                title: format!(
                    "{} · {} {}: 1-NN {:.3}",
                    r.embedder.name, r.task, r.split, r.reference_sequence.accuracy
                ),
                x_label: "nearest reference phase".into(),
                y_label: "true phase".into(),
                chart: Chart::Heatmap { cells },
            }
        })
        .collect();
    figure(name, panels, 4).map(|mut f| {
        f.panel_size = (400, 400);
        f
    })
}

/// One number of a phase's [`PhaseStats`].
type PhaseValue = fn(&PhaseStats) -> f64;

/// Per task: two panels, the reference-sequence 1-NN accuracy and the mean |dphase| by true
/// phase ([`phasebench_train::metrics::NnStats::per_phase`]), one line per offline report
/// (at most 8 per task).
fn phase_accuracy(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "phase-accuracy";
    let mut tasks: Vec<&str> = inputs
        .offline
        .iter()
        .map(|(_, r)| r.task.as_str())
        .collect();
    tasks.sort_unstable();
    tasks.dedup();
    let mut panels = Vec::new();
    for task in tasks {
        let rows: Vec<(String, Vec<PhaseStats>)> = inputs
            .offline
            .iter()
            .filter(|(_, r)| r.task.as_str() == task && !r.reference_sequence.confusion.is_empty())
            .take(8)
            .map(|(_, r)| {
                (
                    format!("{} ({})", r.embedder.name, r.split),
                    r.reference_sequence.per_phase(),
                )
            })
            .collect();
        if rows.is_empty() {
            continue;
        }
        #[expect(clippy::cast_precision_loss, reason = "16 phases")]
        let series = |value: PhaseValue| -> Vec<Series> {
            rows.iter()
                .map(|(label, phases)| Series {
                    label: label.clone(),
                    points: phases
                        .iter()
                        .filter(|p| p.frames > 0)
                        .map(|p| (p.phase as f64, value(p), 0.0))
                        .collect(),
                })
                .collect()
        };
        let metrics: [(&str, &str, PhaseValue); 2] = [
            (
                "reference-sequence 1-NN accuracy",
                "exact-phase accuracy",
                |p| p.accuracy,
            ),
            ("mean |dphase|", "mean |predicted - true phase|", |p| {
                p.mean_abs_error
            }),
        ];
        for (what, y_label, value) in metrics {
            panels.push(Panel {
                title: format!("{task}: {what} by phase"),
                x_label: "true phase".into(),
                y_label: y_label.into(),
                chart: Chart::Bands {
                    series: series(value),
                },
            });
        }
    }
    figure(name, panels, 2)
}

fn embedders(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "embedders";
    let lb = inputs.leaderboard?;
    let panels = lb
        .tables
        .iter()
        .map(|t| Panel {
            title: format!("{}: {}", t.id, t.metrics[0].label),
            x_label: format!(
                "{} ({})",
                t.metrics[0].label,
                if t.metrics[0].higher_is_better {
                    "higher is better"
                } else {
                    "lower is better"
                }
            ),
            y_label: String::new(),
            chart: Chart::Bars {
                bars: t
                    .rows
                    .iter()
                    .map(|r| {
                        let v = &r.values[0];
                        (r.embedder.spec.clone(), v.value, v.ci_low, v.ci_high)
                    })
                    .collect(),
            },
        })
        .collect();
    figure(name, panels, 2)
}

/// Per embedder: each trial's distance to the goal frame relative to its first step, mean ±
/// 2σ per step, over the steps at least a quarter of the trials reached.
#[expect(clippy::cast_precision_loss, reason = "step indices far below 2^52")]
fn rollout_distance(trials: &[TrialRow], suite: &str) -> Vec<Series> {
    by_embedder(trials, suite)
        .into_iter()
        .filter(|(_, ts)| ts.iter().any(|t| t.distance_to_goal.len() > 1))
        .map(|(name, ts)| {
            let longest = ts
                .iter()
                .map(|t| t.distance_to_goal.len())
                .max()
                .unwrap_or(0);
            let points = (0..longest)
                .map_while(|k| {
                    let v: Vec<f64> = ts
                        .iter()
                        .filter_map(|t| {
                            let d0 = f64::from(*t.distance_to_goal.first()?);
                            let d = f64::from(*t.distance_to_goal.get(k)?);
                            (d0 > 0.0).then(|| d / d0)
                        })
                        .collect();
                    (v.len() * 4 >= ts.len() && !v.is_empty()).then(|| {
                        let (m, s) = mean_std(&v);
                        (k as f64, m, 2.0 * s)
                    })
                })
                .collect();
            Series {
                label: name.to_string(),
                points,
            }
        })
        .collect()
}

#[expect(clippy::cast_precision_loss, reason = "16 phases")]
fn reference_distance(r: &OfflineReport) -> Series {
    let v = &r.value_order;
    let top = v
        .distance_mean
        .iter()
        .copied()
        .fold(0.0_f64, f64::max)
        .max(1e-12);
    Series {
        label: format!("{} ({})", r.embedder.name, r.split),
        points: v
            .distance_mean
            .iter()
            .zip(&v.distance_std)
            .enumerate()
            .map(|(p, (m, s))| (p as f64, m / top, 2.0 * s / top))
            .collect(),
    }
}
