//! The paper's figures and the comparisons it left open, built from result files, offline
//! reports and training metrics (never from numbers typed in).
//!
//! | name | from | shows |
//! |---|---|---|
//! | `count-error` | a counting suite's trials | n_final - n_goal vs n_goal, mean ± 2σ per embedder (the paper's counting figure) |
//! | `pouring-error` | `pouring-v2` trials | error in particles vs desired fullness, mean ± 2σ (the paper's pouring figure) |
//! | `pouring-tilted` | `pouring-tilted-v2` trials | the same with the camera rolled (the paper's tilted monitor) |
//! | `distance-to-go` | closed-loop trials and offline reports | embedding distance to the goal frame along rollouts (relative to the first step) and along reference sequences (relative to the largest), mean ± 2σ |
//! | `learning-curves` | `metrics.csv` of training runs | validation reference-sequence 1-NN accuracy and loss per run (sampler comparison) |
//! | `confusion` | offline reports | the reference-sequence 1-NN confusion matrix per embedder (rows: true phase, shares) |
//! | `phase-accuracy` | offline reports | per task, reference-sequence 1-NN accuracy and mean \|dphase\| by true phase, one line per report (where along the task an embedder fails) |
//! | `embedders` | the leaderboard | each table's headline metric per embedder, with its interval |
//!
//! Every figure names an embedder as the scorecard does
//! ([`phasebench_benchmarks::leaderboard::scorecard::display_name`]: a model by its directory,
//! never by a path) and draws it in one colour across panels and figures ([`Names`]). The
//! untrained baselines (`pixels`, `random-init`), whose error bars would dwarf the methods', go
//! to a panel of their own beside the methods' ([`split_off_scale`]).

use std::collections::BTreeMap;
use std::path::Path;

use phasebench_benchmarks::leaderboard::scorecard::{display_name, rollout_distance_curve};
use phasebench_benchmarks::leaderboard::{GoalStats, KnownRuns, Leaderboard};
use phasebench_benchmarks::results::TrialRow;
use phasebench_eval::offline::OfflineReport;
use phasebench_metrics::PhaseStats;

use crate::SiteError;
use crate::plot::{Bar, Chart, Figure, PALETTE, Panel, Series};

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
    /// The training runs embedders are named by (matched by checkpoint digest; the shipped
    /// models always are).
    pub runs: Option<&'a KnownRuns>,
}

/// The baselines' fixed colours (indices into [`PALETTE`]): grey for the ground truth, brown
/// and olive for the two that see no training.
const BASELINE_COLORS: [(&str, usize); 3] = [("oracle", 7), ("pixels", 5), ("random-init", 8)];

/// How every embedder of one set of inputs is named and coloured: one name per (spec,
/// checkpoint) ([`display_name`]), one colour per name across every panel and figure drawn
/// from those inputs: the baselines' fixed, each shipped model's fixed by its place among the
/// shipped models (the 96 px ones first), the other names after them in name order.
#[derive(Debug, Default)]
pub struct Names {
    names: BTreeMap<(String, Option<String>), String>,
    colors: BTreeMap<String, usize>,
}

impl Names {
    /// The names of the embedders of `inputs` (trials, offline reports, training curves).
    pub fn new(inputs: &Inputs<'_>) -> Self {
        let empty = KnownRuns::default();
        let runs = inputs.runs.unwrap_or(&empty);
        let mut names = BTreeMap::new();
        for t in inputs.trials {
            names
                .entry((t.embedder.clone(), t.checkpoint_sha256.clone()))
                .or_insert_with(|| {
                    display_name(
                        &t.embedder,
                        &t.embedder_kind,
                        t.checkpoint_sha256.as_deref(),
                        runs,
                    )
                });
        }
        for (_, r) in inputs.offline {
            let e = &r.embedder;
            names
                .entry((e.name.clone(), e.checkpoint_sha256.clone()))
                .or_insert_with(|| {
                    display_name(&e.name, &e.kind(), e.checkpoint_sha256.as_deref(), runs)
                });
        }
        let mut all: Vec<String> = names.values().map(|n| base(n).to_string()).collect();
        all.extend(inputs.curves.iter().map(|c| base(&c.label).to_string()));
        all.sort();
        all.dedup();
        let fixed = |n: &str| {
            BASELINE_COLORS
                .iter()
                .find(|(b, _)| n.starts_with(b))
                .map(|(_, c)| *c)
        };
        // A name's colour follows from the name alone (a hash), so that one embedder keeps its
        // colour across figures drawn from other inputs; two names of one set that hash alike
        // take the next free colour, in name order.
        // The shipped models first, each always in the same colour (the current 96 px ones
        // take the strong colours), then the inputs' other names in name order.
        let mut shipped = KnownRuns::shipped_names();
        shipped.sort_by_key(|n| (!n.contains("-96-"), n.clone()));
        let order: Vec<&String> = shipped
            .iter()
            .chain(all.iter().filter(|n| !shipped.contains(n)))
            .filter(|n| fixed(n).is_none())
            .collect();
        let free: Vec<usize> = (0..PALETTE.len())
            .filter(|i| BASELINE_COLORS.iter().all(|(_, c)| c != i) && *i != 17)
            .collect();
        let mut colors = BTreeMap::new();
        for n in &all {
            if let Some(c) = fixed(n) {
                colors.insert(n.clone(), c);
            }
        }
        for (k, n) in order.into_iter().enumerate() {
            colors.insert(n.clone(), free[k % free.len()]);
        }
        Self { names, colors }
    }

    /// The name of an embedder spec with this checkpoint.
    pub fn name(&self, spec: &str, checkpoint_sha256: Option<&str>) -> String {
        self.names
            .get(&(spec.to_string(), checkpoint_sha256.map(str::to_string)))
            .cloned()
            .unwrap_or_else(|| phasebench_dataset::text::printable(spec).into_owned())
    }

    /// The colour of a name (`NAME (supervised ceiling, labels)` has `NAME`'s).
    pub fn color(&self, name: &str) -> Option<usize> {
        self.colors.get(base(name)).copied()
    }

    /// A series named and coloured.
    fn series(&self, label: String, points: Vec<(f64, f64, f64)>) -> Series {
        self.series_of(&label.clone(), label, points)
    }

    /// A series in the colour of the embedder `name`, labelled `label`.
    fn series_of(&self, name: &str, label: String, points: Vec<(f64, f64, f64)>) -> Series {
        let color = self.color(name);
        Series {
            label,
            points,
            color,
        }
    }
}

/// A display name without its parenthesized note: `sup-counting-96-v3 (supervised ceiling,
/// labels)` is `sup-counting-96-v3`, the run it names.
fn base(name: &str) -> &str {
    name.split(" (").next().unwrap_or(name)
}

/// Whether a series is a baseline that sees no training (its error can dwarf the methods').
fn is_untrained_baseline(label: &str) -> bool {
    label.starts_with("pixels") || label.starts_with("random-init")
}

/// Splits the series of an error chart: the untrained baselines (`pixels`, `random-init`),
/// whose error bars span most of the task, go to a second list drawn in a panel of their own
/// whenever a method (a trained embedder or the oracle) is beside them, so that the methods'
/// error bars can be read on their own scale.
pub fn split_off_scale(series: Vec<Series>) -> (Vec<Series>, Vec<Series>) {
    if series.iter().all(|s| is_untrained_baseline(&s.label)) {
        return (series, Vec::new());
    }
    series
        .into_iter()
        .partition(|s| !is_untrained_baseline(&s.label))
}

/// An embedder spec and its checkpoint: who a row of trials is.
type Who<'a> = (&'a str, Option<&'a str>);

/// Trials of one suite, by embedder and checkpoint (sorted).
fn by_embedder<'a>(trials: &'a [TrialRow], suite: &str) -> BTreeMap<Who<'a>, Vec<&'a TrialRow>> {
    let mut m: BTreeMap<Who<'a>, Vec<&TrialRow>> = BTreeMap::new();
    for t in trials.iter().filter(|t| t.suite_id == suite) {
        m.entry((t.embedder.as_str(), t.checkpoint_sha256.as_deref()))
            .or_default()
            .push(t);
    }
    m
}

/// Error vs goal per embedder (and checkpoint): `(goal x, mean error, sigmas * std)`.
fn error_series(
    goals: &[GoalStats],
    names: &Names,
    suite: &str,
    x: &dyn Fn(u32) -> f64,
    sigmas: f64,
) -> Vec<Series> {
    let mut rows: BTreeMap<(&str, Option<&str>), Vec<&GoalStats>> = BTreeMap::new();
    for g in goals.iter().filter(|g| g.suite_id == suite) {
        rows.entry((g.embedder.as_str(), g.checkpoint_sha256.as_deref()))
            .or_default()
            .push(g);
    }
    let mut series: Vec<Series> = rows
        .into_iter()
        .map(|((spec, checkpoint), goals)| {
            names.series(
                names.name(spec, checkpoint),
                goals
                    .iter()
                    .map(|g| (x(g.goal_count), g.mean_error, sigmas * g.std_error))
                    .collect(),
            )
        })
        .collect();
    series.sort_by(|a, b| a.label.cmp(&b.label));
    series
}

/// The panels of an error chart: the methods', and beside it the untrained baselines' where
/// they are off the methods' scale ([`split_off_scale`]).
fn error_panels(title: &str, x_label: &str, y_label: &str, series: Vec<Series>) -> Vec<Panel> {
    let (methods, off) = split_off_scale(series);
    let mut panels = vec![Panel {
        title: title.to_string(),
        x_label: x_label.into(),
        y_label: y_label.into(),
        chart: Chart::Whiskers { series: methods },
    }];
    if !off.is_empty() {
        panels.push(Panel {
            title: format!("{title}: untrained baselines"),
            x_label: x_label.into(),
            y_label: y_label.into(),
            chart: Chart::Whiskers { series: off },
        });
    }
    panels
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

/// Twice the standard deviation: the paper's band on every error figure.
const SIGMAS: f64 = 2.0;

fn count_error(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "count-error";
    let names = Names::new(inputs);
    let panels = of(inputs, "counting", false, true)
        .into_iter()
        .flat_map(|suite| {
            error_panels(
                &format!("{suite}: final count error by goal"),
                "n_goal (objects left in the area)",
                "n_final - n_goal (mean ± 2σ)",
                error_series(inputs.goals, &names, suite, &f64::from, SIGMAS),
            )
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
    let names = Names::new(inputs);
    let panels = of(inputs, "pouring", tilted, true)
        .into_iter()
        .flat_map(|suite| {
            error_panels(
                &format!("{suite}: pouring error by desired fullness"),
                "desired fullness (% of full = 345 particles)",
                "final - goal particles (mean ± 2σ)",
                error_series(inputs.goals, &names, suite, &full, SIGMAS),
            )
        })
        .collect();
    figure(name, panels, 2)
}

fn distance_to_go(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "distance-to-go";
    let names = Names::new(inputs);
    let mut panels: Vec<Panel> = ["counting", "pouring"]
        .iter()
        .filter_map(|task| of(inputs, task, false, false).first().copied())
        .map(|suite| Panel {
            title: format!("{suite}: distance to the goal frame along rollouts"),
            x_label: "policy step".into(),
            y_label: "distance / first step's (mean ± 2σ)".into(),
            chart: Chart::Bands {
                series: rollout_distance(inputs.trials, &names, suite),
            },
        })
        .collect();
    for task in ["counting", "pouring"] {
        let series: Vec<Series> = inputs
            .offline
            .iter()
            .filter(|(_, r)| r.task.as_str() == task && !r.value_order.distance_mean.is_empty())
            .map(|(_, r)| reference_distance(r, &names))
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
    let names = Names::new(inputs);
    let pick = |k: usize| -> Vec<Series> {
        inputs
            .curves
            .iter()
            .map(|c| {
                names.series(
                    c.label.clone(),
                    c.points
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
                )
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
    let names = Names::new(inputs);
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
                    names.name(&r.embedder.name, r.embedder.checkpoint_sha256.as_deref()),
                    r.task,
                    r.split,
                    r.reference_sequence.accuracy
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
/// phase ([`phasebench_metrics::NnStats::per_phase`]), one line per offline report
/// (at most 8 per task).
fn phase_accuracy(inputs: &Inputs<'_>) -> Option<Figure> {
    let name = "phase-accuracy";
    let names = Names::new(inputs);
    let mut tasks: Vec<&str> = inputs
        .offline
        .iter()
        .map(|(_, r)| r.task.as_str())
        .collect();
    tasks.sort_unstable();
    tasks.dedup();
    let mut panels = Vec::new();
    for task in tasks {
        let rows: Vec<(String, String, Vec<PhaseStats>)> = inputs
            .offline
            .iter()
            .filter(|(_, r)| r.task.as_str() == task && !r.reference_sequence.confusion.is_empty())
            .take(8)
            .map(|(_, r)| {
                let name = names.name(&r.embedder.name, r.embedder.checkpoint_sha256.as_deref());
                (
                    format!("{name} ({})", r.split),
                    name,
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
                .map(|(label, name, phases)| {
                    names.series_of(
                        name,
                        label.clone(),
                        phases
                            .iter()
                            .filter(|p| p.frames > 0)
                            .map(|p| (p.phase as f64, value(p), 0.0))
                            .collect(),
                    )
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
    let names = Names::new(inputs);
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
                        let label =
                            names.name(&r.embedder.spec, r.embedder.checkpoint_sha256.as_deref());
                        Bar {
                            color: names.color(&label),
                            label,
                            value: v.value,
                            interval: v.ci_low.zip(v.ci_high),
                        }
                    })
                    .collect(),
            },
        })
        .collect();
    figure(name, panels, 2)
}

/// Per embedder: each trial's distance to the goal frame relative to its first step, mean ±
/// 2σ per step, over the steps at least a quarter of the trials reached
/// ([`rollout_distance_curve`], the curve the scorecard's `rollout_distance_tau` reads).
#[expect(clippy::cast_precision_loss, reason = "step indices far below 2^52")]
fn rollout_distance(trials: &[TrialRow], names: &Names, suite: &str) -> Vec<Series> {
    let mut series: Vec<Series> = by_embedder(trials, suite)
        .into_iter()
        .filter(|(_, ts)| ts.iter().any(|t| t.distance_to_goal.len() > 1))
        .map(|((spec, checkpoint), ts)| {
            let points = rollout_distance_curve(&ts)
                .into_iter()
                .enumerate()
                .map(|(k, (m, s))| (k as f64, m, 2.0 * s))
                .collect();
            names.series(names.name(spec, checkpoint), points)
        })
        .collect();
    series.sort_by(|a, b| a.label.cmp(&b.label));
    series
}

#[expect(clippy::cast_precision_loss, reason = "16 phases")]
fn reference_distance(r: &OfflineReport, names: &Names) -> Series {
    let v = &r.value_order;
    let top = v
        .distance_mean
        .iter()
        .copied()
        .fold(0.0_f64, f64::max)
        .max(1e-12);
    let name = names.name(&r.embedder.name, r.embedder.checkpoint_sha256.as_deref());
    names.series_of(
        &name,
        format!("{name} ({})", r.split),
        v.distance_mean
            .iter()
            .zip(&v.distance_std)
            .enumerate()
            .map(|(p, (m, s))| (p as f64, m / top, 2.0 * s / top))
            .collect(),
    )
}
